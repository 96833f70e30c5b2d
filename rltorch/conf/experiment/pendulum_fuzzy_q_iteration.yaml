# @package _global_
# Fuzzy Q-iteration on the torch Pendulum-v1 (deck 000 slides 22, 38-40): 21 x 21 triangular cores
# over (theta, thetadot), 5 torques, gamma 0.99; about 1,400 sweeps to tol 1e-6, a second of planning.
# No env steps: the step of every log, evaluation and checkpoint is the sweep.
defaults:
  - override /algo: fuzzy_q_iteration
  - override /approximator: fuzzy
experiment: pendulum_fuzzy_q_iteration
env:
  num_envs: 1
  num_actions: 5
approximator:
  num_points: [21, 21]
algo:
  gamma: 0.99
eval:
  every: 250
  episodes: 100
logger:
  scalars_every: 10
  histograms_every: 0
  surfaces_every: 250
checkpoint:
  every: 500
