# @package _global_
# Normalized RBFs (11 x 11, angle periodic) on the pendulum's (theta, thetadot), deck 000 slide 45.
defaults:
  - override /approximator: rbf
experiment: pendulum_rbf
algo:
  lr: 0.005
