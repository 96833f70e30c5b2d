# @package _global_
# Averaging RL for feed-forward networks: averaging update on a softmax-output trunk.
# algo.trunk=frozen|averaging|standard picks how the trunk learns. Plumbing only: untuned, it does not
# yet learn the pendulum in 30k steps (Adam lr 2e-3 or 0.02, SGD lr 5, softmax temperature 1 or 0.2).
defaults:
  - override /approximator: averaging_mlp
experiment: averaging_mlp
algo:
  update: averaging
  trunk: standard
