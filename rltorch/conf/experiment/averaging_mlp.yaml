# @package _global_
# Averaging RL for feed-forward networks: averaging update on a softmax-output trunk.
# algo.trunk=frozen|averaging|standard picks how the trunk learns. The head follows the averaging
# rule by plain SGD with alpha = head_lr = 1 (mean over the batch, so each step is a convex
# combination; Adam would break it), the trunk Adam at algo.lr. Best found so far, NOT yet at -200:
# 15k steps on env=pendulum reach a best eval of about -550 (final about -730) vs -1040 untuned.
# The trunk collapses onto ~30 of the 64 prototypes (w max ~0.85), too coarse for the swing-up.
defaults:
  - override /approximator: averaging_mlp
experiment: averaging_mlp
algo:
  update: averaging
  trunk: standard
  head_optimizer: sgd
  head_lr: 1.0
  tau: 0.05
  updates_per_step: 1.0
approximator:
  temperature: 0.1
