# @package _global_
# The main job's algorithm on Gymnasium's own Pendulum-v1 (benchmark against SB3 SAC).
defaults:
  - override /env: gym_pendulum
experiment: gym_pendulum_mlp
