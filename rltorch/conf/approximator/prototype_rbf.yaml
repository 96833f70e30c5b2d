# Normalised RBF network on a learned embedding (trainable centres and widths), for algo.update=averaging.
defaults:
  - /schema/approximator/prototype_rbf@_here_
