# @package _global_
# Averaging RL as the critic of the replay actor-critic on FetchReach-v4 (deck 001: "we have extended
# averaging RL to feed-forward neural networks and plan to use this algorithm for robot control"):
# experiment=fetch_reach (DDPG + HER, the HER baselines' schedule, 2 x 64 actor) with the averaging
# network as the critic, Q(z, u) = sum_i w_i([z, u]) theta_i, w the softmax over the 16 nearest of 256
# trainable centres in a 3-D embedding e = tanh(MLP 256-256 of [z, u]) (the prototype network of
# experiment=fetch_reach_averaging, reading the action as an input). The head follows the averaging
# rule by plain SGD, each entry moving alpha = 0.5 of the way to the w-weighted mean of its batch
# targets (a convex combination: max|theta| stays within max(max|theta_0|, r_max / (1 - gamma)) = 50,
# tests/test_fetch_averaging.py), the trunk the standard TD loss with Adam; the actor climbs
# dQ/du = sum_i theta_i dw_i/du. Benchmark: python scripts/bench_fetch.py --learners ddpg_her ddpg_her_averaging.
defaults:
  - /experiment/fetch_reach@_global_
  - override /approximator: prototype_rbf
experiment: fetch_reach_ddpg_averaging
algo:
  update: averaging
  trunk: standard
  head_optimizer: sgd
  head_lr: 0.5
  reduction: per_parameter
approximator:
  hidden: [256, 256]
  num_prototypes: 256
  embedding_dim: 3
  width: 0.1
  top_k: 16
  bounded: true
