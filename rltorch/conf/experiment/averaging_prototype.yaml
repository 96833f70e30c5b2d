# @package _global_
# Averaging Q-learning on a learned prototype network (README, "Averaging RL for feed-forward
# networks"; results/averaging/): w_i(x) = softmax_i(-||e(x) - c_i||^2 / (2 s_i^2)) over the 16 nearest
# of 256 trainable centres c_i in a 2-D embedding e = tanh(MLP 64-64) (bounded: e stays in the box
# [-1, 1]^2 the centres start in), Q(x, u) = sum_i w_i(x) theta_{i,u}. The head follows the averaging
# rule (plain SGD, per_parameter: each entry moves alpha = 0.1 of the way to the w-weighted mean of
# its batch targets, a convex combination, so max|theta| stays within max(max|theta_0|, r_max / (1 -
# gamma))); the trunk (embedding, centres, widths) the standard TD loss with Adam, plus the
# load-balancing term 0.03 (N sum_i wbar_i^2 - 1) on the batch-mean weights wbar, for the first
# 14,000 updates (about 15k env steps); then the trunk is frozen and the rest is averaging RL with
# fixed normalised features (no more trunk drift; the head keeps its constant step). Bench, 3 seeds
# x 50k steps: eval at 50k -193 / -138 / -145, judged on 100 unseen starts -186 / -145 / -230
# (the kept best policy, eval.keep_best=true: -137 / -138 / -177).
# Why bounded: without it the trunk maps the rarely replayed hanging-down states outside the
# centres' cloud, where one prototype takes w ~ 1 over the whole region (Q constant there, the greedy
# torque constant, the pendulum never pumps) and the saturated softmax passes no gradient back to
# undo it; with the trunk still moving (total variation 0.7-0.96 of w between checkpoints 5k steps
# apart) regions collapse and recover, the late drift of the first preset (7-24 % of unseen starts
# failed, seed 2). Measurements: README, results/averaging/drift_runs.jsonl.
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
  bounded: true
  load_balance: 0.03
  trunk_updates: 14000
