# @package _global_
# FetchPush-v4 with hindsight experience replay: the replay actor-critic (DDPG) with the HER
# baselines' targets (lr 1e-3, gamma 0.98, targets clipped to [-1 / (1 - gamma), 0], action penalty
# 1.0, Gaussian noise 0.2 plus 30% random actions) and two baseline workers' worth of data per cycle:
# 4 copies x 50-step episodes, then 40 critic updates of batch 512 (the single-worker schedule, 2
# episodes and batch 256, is fragile on Push). Smaller and cheaper than the baselines' 3 x 256:
# 2 x 256 networks and the actor and targets stepped on every second critic update (TD3's delay,
# Polyak tau 0.00256 per actor step, the baselines' 0.95 per 40 critic updates); tuned on seeds 0
# and 1 (15.9 and 13.7 training minutes to eval success 0.95, where 3 x 256 every update took 31
# and 35). Evaluations of 50 goals, so the stop at 0.95 is less optimistic than with 20. The copies
# run in an AsyncCollector worker process, so collection and learning use both cores.
# Results: scripts/bench_fetch.py --push, docs/fetch.md.
defaults:
  - override /algo: actor_critic_replay
  - override /env: fetch_push
  - override /approximator: mlp
  - override /actor@_global_.actor: mlp
experiment: fetch_push
train:
  total_steps: 1000000
env:
  num_envs: 4
collector:
  backend: async
algo:
  loss: ddpg
  gamma: 0.98
  reward_scale: 1.0
  actor_lr: 1e-3
  critic_lr: 1e-3
  batch_size: 512
  buffer_size: 1000000
  learning_starts: 0
  frames_per_batch: 200
  updates_per_step: 0.2
  tau: 0.00256
  policy_delay: 2
  action_l2: 1.0
  target_low: -50.0
  target_high: 0.0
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
  hidden: [256, 256]
  init: normal
  init_std: 0.01
actor:
  hidden: [256, 256]
  init: normal
  init_std: 0.01
eval:
  every: 10000
  episodes: 50
logger:
  scalars_every: 2000
  surfaces_every: 0
  histograms_every: 50000
  video_every: 200000
checkpoint:
  every: 20000
