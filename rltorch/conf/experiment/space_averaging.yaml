# @package _global_
# Averaging Q-learning with the averaging (prototype) network of experiment=averaging_prototype on
# env=space (three_planets): w_i(x) = softmax_i(-||e(x) - c_i||^2 / (2 s_i^2)) over the 16 nearest of
# 256 trainable centres in a 4-D bounded embedding e = tanh(MLP 128-128) of the 8-D observation,
# Q(x, u) = sum_i w_i(x) theta_{i,u}; the head follows the averaging rule (plain SGD, per_parameter,
# alpha = 0.1: a convex combination, so max|theta| stays within max(max|theta_0|, r_max / (1 - gamma))),
# the trunk the standard TD loss with Adam and the load-balancing term, frozen after trunk_updates.
# Same actions, discount and exploration as experiment=space_mlp; results: scripts/bench_space.py.
defaults:
  - override /env: space
  - override /approximator: prototype_rbf
experiment: space_averaging
algo:
  gamma: 0.99
  update: averaging
  trunk: standard
  head_optimizer: sgd
  head_lr: 0.1
  reduction: per_parameter
  updates_per_step: 0.5
  tau: 0.05
  exploration:
    steps: 15000
approximator:
  hidden: [128, 128]
  num_prototypes: 256
  embedding_dim: 4
  width: 0.1
  top_k: 16
  bounded: true
  load_balance: 0.03
  trunk_updates: 15000
eval:
  every: 5000
  episodes: 32
