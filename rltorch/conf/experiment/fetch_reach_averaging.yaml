# @package _global_
# Averaging RL on Fetch (deck 001: "we have extended averaging RL to feed-forward neural networks and
# plan to use this algorithm for robot control"): experiment=fetch_reach_q (approximate Q-learning +
# HER, 81 actions, z = norm([observation, desired_goal])) with the averaging network as the critic.
# Q(z, u) = sum_i w_i(z) theta_{i,u}, w = softmax over the 16 nearest of 256 trainable centres in a
# 3-D embedding e = tanh(MLP 256-256) (the prototype network of experiment=averaging_prototype, sized
# for the 13-D goal-conditioned input); the head follows the averaging rule by plain SGD, each entry
# moving alpha = 0.5 of the way to the w-weighted mean of its batch targets (a convex combination:
# max|theta| stays within max(max|theta_0|, r_max / (1 - gamma)) = 50 on Fetch's {-1, 0} rewards,
# tests/test_fetch_averaging.py), the trunk the standard TD loss with Adam. One update per env step and
# Polyak 0.05 (the standard net's 0.4 and 0.005 left it at 0.25 success after 10k steps, seed 5).
# Tuned on seeds 5 and 6 only; benchmark: python scripts/bench_fetch.py --learners q_her q_her_averaging.
defaults:
  - override /algo: approx_q
  - override /env: fetch_reach
  - override /approximator: prototype_rbf
experiment: fetch_reach_averaging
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
  target_update: soft
  double_q: true
  input_norm: true
  her:
    enabled: true
  exploration:
    schedule: linear
    start: 1.0
    end: 0.1
    steps: 2000
  update: averaging
  trunk: standard
  head_optimizer: sgd
  head_lr: 0.5
  reduction: per_parameter
  updates_per_step: 1.0
  tau: 0.05
approximator:
  hidden: [256, 256]
  num_prototypes: 256
  embedding_dim: 3
  width: 0.1
  top_k: 16
  bounded: true
  load_balance: 0.03
eval:
  every: 500
  episodes: 20
logger:
  scalars_every: 500
  surfaces_every: 0
  histograms_every: 0
checkpoint:
  every: 2000
