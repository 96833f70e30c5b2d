# @package _global_
# CMAC (8 tilings of 10 x 10) on the pendulum's (theta, thetadot), deck 001.
defaults:
  - override /approximator: cmac
experiment: pendulum_cmac
algo:
  lr: 0.005
