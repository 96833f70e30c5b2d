# @package _global_
# FetchReach-v4 with hindsight experience replay: the replay form of the Gaussian-exploration
# actor-critic (DDPG) on goal-conditioned inputs norm([observation, desired_goal]), the HER
# baselines' schedule: 2 copies x 50-step episodes per cycle, 40 updates of batch 256 per cycle,
# lr 1e-3, Polyak 0.95 per cycle, Gaussian noise 0.2 plus 30% random actions, gamma 0.98, with
# 2 x 64 networks (the baselines' 3 x 256 need as many env steps here at 3-4 times the update
# cost: scripts/bench_fetch.py; experiment=fetch_push keeps 3 x 256).
defaults:
  - override /algo: actor_critic_replay
  - override /env: fetch_reach
  - override /approximator: mlp
  - override /actor@_global_.actor: mlp
experiment: fetch_reach
train:
  total_steps: 5000
env:
  num_envs: 2
algo:
  loss: ddpg
  gamma: 0.98
  reward_scale: 1.0
  actor_lr: 1e-3
  critic_lr: 1e-3
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 0
  frames_per_batch: 100
  updates_per_step: 0.4
  tau: 0.00128
  input_norm: true
  her:
    enabled: true
    strategy: future
    ratio: 0.8
  exploration:
    schedule: constant
    start: 0.2
    random_prob: 0.3
approximator:
  hidden: [64, 64]
  init: normal
  init_std: 0.01
actor:
  hidden: [64, 64]
  init: normal
  init_std: 0.01
eval:
  every: 500
  episodes: 20
logger:
  scalars_every: 500
  surfaces_every: 0
  histograms_every: 0
checkpoint:
  every: 1000
