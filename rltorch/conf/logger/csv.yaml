# TensorBoard plus TorchRL's CSVLogger: every scalar also in <run_dir>/csv/scalars/<tag>.csv (step,value).
defaults:
  - /schema/logger/logger@_here_
tracker: csv
