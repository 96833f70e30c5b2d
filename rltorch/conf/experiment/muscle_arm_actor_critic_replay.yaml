# @package _global_
# The replay form of the actor-critic on env=muscle_arm: TD3 (twin Q-critics on [x, u], target smoothing,
# actor along dQ/du every 2 critic updates, Polyak tau 0.005), MLP 256-256 actor (tanh into [0, 5] bar) and
# critics, 8 copies, one update per env step after 2,000 steps, gamma 0.95, rewards scaled by 0.1, Gaussian
# exploration sigma = 0.2 of the half-range, 40k env steps, and a reward of +1 for every step inside the
# 2 cm ring (env.kwargs.hold_reward: without it 1 cm closer earns less than the pressure it costs).
# Tuned on seeds 1-3 (eval success 1.00 at 40k on seeds 2 and 3); results: scripts/bench_muscle_arm.py,
# docs/environments.md (at 20k steps without the bonus: 9-41 % of 100 unseen targets held, the PID 100 %).
defaults:
  - override /env: muscle_arm
  - override /algo: actor_critic_replay
  - override /actor: mlp
  - override /approximator: mlp
experiment: muscle_arm_actor_critic_replay
train:
  total_steps: 40000
env:
  num_envs: 8
  kwargs:
    hold_reward: 1.0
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
