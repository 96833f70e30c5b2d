# @package _global_
# Fuzzy Q-iteration on deck 000's DC-motor pendulum (swing-up from hanging down, 3 V, Ts 5 ms):
# 41 x 41 cores, 9 voltages, gamma 0.98 per step (scripts/bench_fuzzy_q_iteration.py: the greedy
# policy swings up from 100 of 100 starts near hanging down at this resolution, 0 at 21 x 21).
defaults:
  - override /algo: fuzzy_q_iteration
  - override /env: dc_motor_pendulum
  - override /approximator: fuzzy
experiment: dc_motor_fuzzy_q_iteration
env:
  num_envs: 1
  num_actions: 9
approximator:
  num_points: [41, 41]
algo:
  gamma: 0.98
eval:
  every: 250
  episodes: 16
logger:
  scalars_every: 10
  histograms_every: 0
  surfaces_every: 250
checkpoint:
  every: 500
