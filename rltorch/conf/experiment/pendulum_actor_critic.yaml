# @package _global_
# Deck 000's Gaussian-exploration actor-critic, online, on the batched torch pendulum: CACLA's actor
# rule, 15 x 15 fuzzy (triangular) actor h(x) and critic V(x) as in the lecture's demo, 1024 copies
# stepped together with one Adam update per step over all copies, Gaussian exploration with sigma =
# 0.5 of the half-range (1 N m). See the README's benchmark.
defaults:
  - override /algo: cacla
  - override /actor: fuzzy
  - override /approximator: fuzzy
experiment: pendulum_actor_critic
train:
  total_steps: 3000000
env:
  num_envs: 1024
algo:
  frames_per_batch: 1024
  actor_lr: 0.1
  critic_lr: 0.1
  exploration:
    start: 0.5
eval:
  every: 102400
checkpoint:
  every: 1000000
logger:
  scalars_every: 51200
  histograms_every: 500000
  surfaces_every: 500000
