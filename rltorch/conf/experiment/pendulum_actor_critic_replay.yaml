# @package _global_
# The replay form of the actor-critic on gymnasium's Pendulum-v1: DDPG through TorchRL's DDPGLoss
# (Q-critic on [x, u], actor along dQ/du, Polyak targets), MLP 64 x 64 actor and critic, Gaussian
# exploration sigma = 0.3 of the half-range, one update per env step after 200 random steps, Polyak
# tau = 0.03 (tuned on seeds 100-109: -200 by 2,000 env steps in 8 of 10 against 0 of 10 with 0.005).
defaults:
  - override /algo: actor_critic_replay
  - override /env: gym_pendulum
experiment: pendulum_actor_critic_replay
train:
  total_steps: 30000
env:
  num_envs: 1
algo:
  loss: ddpg
  learning_starts: 200
  frames_per_batch: 8
  tau: 0.03
  exploration:
    start: 0.3
eval:
  every: 1000
