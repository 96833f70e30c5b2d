# @package _global_
# Standard Q-learning with an MLP on env=space (three_planets): 9 actions (thrust {0, 0.25, 0.5} x turn
# {-pi, 0, pi}), gamma 0.99 (an episode to the goal is about 190 steps), epsilon 1 -> 0.05 over 15k steps.
# The standard network beside experiment=space_averaging; results: scripts/bench_space.py, docs/averaging.md.
defaults:
  - override /env: space
experiment: space_mlp
algo:
  gamma: 0.99
  updates_per_step: 0.5
  exploration:
    steps: 15000
approximator:
  hidden: [128, 128]
eval:
  every: 5000
  episodes: 32
