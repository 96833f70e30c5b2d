# TensorBoard plus Weights & Biases (pip install -c constraints.txt -e .[wandb]): scalars, images, videos,
# histograms and the config. Offline by default (<run_dir>/wandb; upload with `wandb sync <run_dir>/wandb/offline-run-*`);
# logger.wandb_mode=online logs to the server (after `wandb login`).
defaults:
  - /schema/logger/logger@_here_
tracker: wandb
