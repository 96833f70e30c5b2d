# @package _global_
# FetchReach-v4 with hindsight experience replay and soft actor-critic: experiment=fetch_reach's
# schedule (2 copies x 50-step episodes per cycle, 40 updates of batch 256 per cycle, lr 1e-3,
# gamma 0.98, normalised inputs norm([observation, desired_goal]), HER future 0.8, 2 x 64
# networks) with SAC's own exploration (the policy's noise, alpha from 0.1 tuned toward entropy -4;
# alpha from 1 needs 4,000 env steps instead of 2,000-2,500: scripts/bench_fetch.py, seeds 0-2).
defaults:
  - override /algo: sac
  - override /env: fetch_reach
  - override /approximator: mlp
  - override /actor@_global_.actor: mlp
experiment: fetch_reach_sac
train:
  total_steps: 5000
env:
  num_envs: 2
algo:
  gamma: 0.98
  actor_lr: 1e-3
  critic_lr: 1e-3
  alpha_lr: 1e-3
  init_alpha: 0.1
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 0
  frames_per_batch: 100
  updates_per_step: 0.4
  tau: 0.005
  input_norm: true
  her:
    enabled: true
    strategy: future
    ratio: 0.8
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
