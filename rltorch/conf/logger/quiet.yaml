# No TensorBoard files, no progress bar: for tests and benchmarks.
defaults:
  - /schema/logger/logger@_here_
tensorboard: false
video: false
histograms_every: 0
surfaces_every: 0
progress: false
