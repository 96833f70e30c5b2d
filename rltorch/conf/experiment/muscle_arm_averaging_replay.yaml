# @package _global_
# experiment=muscle_arm_actor_critic_replay (TD3, the hold bonus, 40k env steps) with deck 001's averaging
# network as both critics: Q(x, u) = sum_i w_i([x, u]) theta_i, w the softmax over the 16 nearest of 256
# trainable centres in a bounded 4-D embedding e = tanh(MLP 256-256) (the prototype network of
# experiment=fetch_reach_averaging), the heads by the averaging rule (algo.update=averaging), the trunk by
# the standard TD loss with the heads held (algo.trunk=standard), load balance 0.03; Adam for both, so
# the heads' bound is not guaranteed. Tried once on seed 1 (eval success 0.53 at 40k, rising) and frozen.
# Results: scripts/bench_muscle_arm.py, docs/environments.md.
defaults:
  - muscle_arm_actor_critic_replay
  - override /approximator: prototype_rbf
experiment: muscle_arm_averaging_replay
algo:
  update: averaging
  trunk: standard
approximator:
  hidden: [256, 256]
  num_prototypes: 256
  embedding_dim: 4
  top_k: 16
  bounded: true
  load_balance: 0.03
