# @package _global_
# CACLA (Van Hasselt & Wiering 2007: move h(x) toward the explored u only where Delta > 0) on env=muscle_arm,
# online: MLP 64-64 actor (tanh-squashed into [0, 5] bar per muscle) and MLP 64-64 critic V(x), 64 copies,
# TD(lambda = 0.9) over 8 steps per copy per update, Adam 1e-3 both, gamma 0.95 (a reach takes about
# 30 steps of 0.05 s), rewards scaled by 0.1, Gaussian exploration sigma = 0.3 -> 0.05 of the half-range
# (2.5 bar) over the run. Results: scripts/bench_muscle_arm.py, docs/environments.md.
# Measured (5 seeds x 200k steps, 100 unseen targets): 0 % held, 9-38 cm off at the end; the PID reference 100 %.
defaults:
  - override /env: muscle_arm
  - override /algo: cacla
  - override /actor: mlp
  - override /approximator: mlp
experiment: muscle_arm_actor_critic
train:
  total_steps: 200000
env:
  num_envs: 64
algo:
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
eval:
  every: 20000
  episodes: 32
