# @package _global_
# Fuzzy triangular partition (15 x 15) on the pendulum's (theta, thetadot), deck 000 slide 38.
defaults:
  - override /approximator: fuzzy
experiment: pendulum_fuzzy
algo:
  lr: 0.02
