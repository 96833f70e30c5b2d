# @package _global_
# experiment=muscle_arm_actor_critic with an averaging-network critic: V(x) = sum_i w_i(x) theta_i with
# w = softmax(MLP 64-64 / 0.5) (nonnegative, sums to 1), the head theta by deck 001's averaging rule
# (algo.update=averaging: each theta_i moves toward the TD target by a convex step, so max|theta| stays within
# max(max|theta_0|, r_max / (1 - gamma))), the trunk by the standard TD loss. Same actor, copies, discount,
# exploration and budget as the MLP critic. Results: scripts/bench_muscle_arm.py, docs/environments.md.
defaults:
  - override /env: muscle_arm
  - override /algo: cacla
  - override /actor: mlp
  - override /approximator: averaging_mlp
experiment: muscle_arm_averaging_critic
train:
  total_steps: 200000
env:
  num_envs: 64
algo:
  update: averaging
  gamma: 0.95
  reward_scale: 0.1
  estimator: td_lambda
  lmbda: 0.9
  frames_per_batch: 512
  actor_lr: 0.001
  critic_lr: 0.001
  actor_squash: tanh
  exploration:
    schedule: linear
    start: 0.3
    end: 0.05
    steps: 200000
approximator:
  temperature: 0.5
eval:
  every: 20000
  episodes: 32
