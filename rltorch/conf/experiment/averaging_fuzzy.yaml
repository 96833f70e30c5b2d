# @package _global_
# Averaging Q-learning with fixed normalised features (15 x 15 fuzzy cores), the best online
# fixed-feature averager measured (README, "Averaging RL for feed-forward networks"; results/averaging/). The head
# follows the averaging rule with per_parameter steps (alpha = 0.3 of the way to each entry's
# w-weighted batch target, always a convex combination) and the behaviour is uniformly random:
# epsilon-greedy data ties the action taken to the state's position inside a cell, which biases
# theta_{i,u} - theta_{i,u'} (measured: -912 best at eps 0.05 vs -279 / -736 (seeds 0 / 1) at eps 1 on env=pendulum, 20k
# steps). NOT at -200: one action per state leaves theta's action differences noisier than the
# advantages they estimate; backing up every action through the model at the same replayed states
# reaches -162 (results/averaging/diagnosis.md). The learned-prototype averager that does reach -200
# is experiment=averaging_prototype.
defaults:
  - override /approximator: fuzzy
experiment: averaging_fuzzy
algo:
  update: averaging
  optimizer: sgd
  lr: 0.3
  reduction: per_parameter
  grad_clip: null
  updates_per_step: 1.0
  tau: 0.05
  exploration:
    schedule: constant
    start: 1.0
