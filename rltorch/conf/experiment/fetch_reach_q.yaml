# @package _global_
# The comparison on FetchReach-v4: approximate Q-learning with experience replay and hindsight
# relabelling, the 4-D action discretised to 3 values per dimension (81 joint actions, deck 000
# slide 37), an MLP Q(z, .) on z = norm([observation, desired_goal]).
defaults:
  - override /algo: approx_q
  - override /env: fetch_reach
  - override /approximator: mlp
experiment: fetch_reach_q
train:
  total_steps: 10000
env:
  num_envs: 2
  num_actions: 3
algo:
  gamma: 0.98
  reward_scale: 1.0
  lr: 1e-3
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 0
  frames_per_batch: 100
  updates_per_step: 0.4
  target_update: soft
  tau: 0.005
  double_q: true
  input_norm: true
  her:
    enabled: true
  exploration:
    schedule: linear
    start: 1.0
    end: 0.1
    steps: 2000
approximator:
  hidden: [256, 256]
eval:
  every: 500
  episodes: 20
logger:
  scalars_every: 500
  surfaces_every: 0
  histograms_every: 0
checkpoint:
  every: 2000
