# @package _global_
# Soft actor-critic on gymnasium's Pendulum-v1: tanh-squashed Gaussian actor, twin Q-critics on
# [x, u] with Polyak targets, alpha tuned toward entropy -1; MLP 64 x 64 networks, lr 1e-3
# (rl-zoo's Pendulum-v1 SAC), one update per env step after 100 random steps; tau 0.01 (0.005:
# 3,000-4,000 env steps to -200 instead of 2,000-3,000, seeds 0-2).
defaults:
  - override /algo: sac
  - override /env: gym_pendulum
experiment: pendulum_sac
train:
  total_steps: 20000
env:
  num_envs: 1
algo:
  learning_starts: 100
  frames_per_batch: 8
  tau: 0.01
  actor_lr: 1e-3
  critic_lr: 1e-3
  alpha_lr: 1e-3
eval:
  every: 1000
