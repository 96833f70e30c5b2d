# Soft actor-critic: tanh-squashed Gaussian actor, twin Q-critics on [x, u], entropy temperature tuned.
defaults:
  - /schema/algo/sac@_here_
  - override /actor@_global_.actor: mlp
