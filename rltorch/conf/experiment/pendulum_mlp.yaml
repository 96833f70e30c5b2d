# @package _global_
# The main job, spelled out: DQN-style approximate Q-learning, MLP 64x64, 5 actions, torch pendulum.
# Reaches a mean greedy return of -200 in about 7k env steps (~6 s of training on 2 CPU cores).
experiment: pendulum_mlp
