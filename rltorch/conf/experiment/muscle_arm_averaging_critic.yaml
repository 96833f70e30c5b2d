# @package _global_
# experiment=muscle_arm_actor_critic with an averaging-network critic: V(x) = sum_i w_i(x) theta_i with
# w = softmax(MLP 64-64 / 0.5) (nonnegative, sums to 1), the head theta by deck 001's averaging objective
# (algo.update=averaging: 1/2 sum_i w_i (y - theta_i)^2; its plain-SGD step is convex and keeps max|theta| within
# max(max|theta_0|, r_max / (1 - gamma)); algo.critic_optimizer=sgd algo.critic_lr=1.0 gives that step, while
# the preset, as measured below, keeps Adam for both, so the bound is not guaranteed here); the trunk stays at
# its random init (the averaging loss reads the features
# detached). critic_lr 0.05 (Adam): at the MLP critic's 1e-3 the 64 head entries stay near 0 while
# the targets are about -4, Delta < 0 everywhere and CACLA never moves the actor (measured: the first
# benchmark). Same actor, copies, discount, exploration and budget as the MLP critic.
# Results: scripts/bench_muscle_arm.py, docs/environments.md.
# Measured (5 seeds x 200k steps, 100 unseen targets): 0-1 % held, 7-11 cm off at the end; the PID reference 100 %.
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
  critic_lr: 0.05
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
