# The averaging network: an MLP trunk with softmax / normalized-relu output, for algo.update=averaging.
defaults:
  - /schema/approximator/averaging_mlp@_here_
