# @package _global_
# Averaging Q-learning on a learned prototype network (README, "Averaging RL for feed-forward
# networks"; results/averaging/): w_i(x) = softmax_i(-||e(x) - c_i||^2 / (2 s_i^2)) over the 16 nearest
# of 256 trainable centres c_i in a 2-D embedding e (MLP 64-64), Q(x, u) = sum_i w_i(x) theta_{i,u}.
# The head follows the averaging rule (plain SGD, per_parameter: each entry moves alpha = 0.1 of the
# way to the w-weighted mean of its batch targets, a convex combination, so max|theta| stays within
# max(max|theta_0|, r_max / (1 - gamma))); the trunk (embedding, centres, widths) the standard TD loss
# with Adam. Small local cells in an embedding trained on the TD error keep the within-cell spread
# of y below the action differences, which state cells of a fixed grid do not (results/averaging/diagnosis.md).
defaults:
  - override /approximator: prototype_rbf
experiment: averaging_prototype
algo:
  update: averaging
  trunk: standard
  head_optimizer: sgd
  head_lr: 0.1
  reduction: per_parameter
  updates_per_step: 1.0
  tau: 0.05
approximator:
  hidden: [64, 64]
  num_prototypes: 256
  embedding_dim: 2
  width: 0.05
  top_k: 16
