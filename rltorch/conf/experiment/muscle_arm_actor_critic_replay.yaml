# @package _global_
# The replay form of the actor-critic on env=muscle_arm: TD3 (twin Q-critics on [x, u], target smoothing,
# actor along dQ/du every 2 critic updates, Polyak tau 0.005), MLP 256-256 actor (tanh into [0, 5] bar) and
# critics, 8 copies, one update per env step after 2,000 steps, gamma 0.95, rewards scaled by 0.1, Gaussian
# exploration sigma = 0.2 of the half-range. Results: scripts/bench_muscle_arm.py, docs/environments.md.
# Measured (5 seeds x 20k steps, 100 unseen targets): 9-41 % held (mean 21 %), 1.2 cm off at the end; the PID 100 %.
defaults:
  - override /env: muscle_arm
  - override /algo: actor_critic_replay
  - override /actor: mlp
  - override /approximator: mlp
experiment: muscle_arm_actor_critic_replay
train:
  total_steps: 20000
env:
  num_envs: 8
algo:
  loss: td3
  gamma: 0.95
  reward_scale: 0.1
  learning_starts: 2000
  frames_per_batch: 64
  batch_size: 256
  updates_per_step: 1.0
  exploration:
    start: 0.2
actor:
  hidden: [256, 256]
approximator:
  hidden: [256, 256]
eval:
  every: 5000
  episodes: 32
