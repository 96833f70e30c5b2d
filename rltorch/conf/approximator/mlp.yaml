# A feed-forward Q-network: LinearQ(MLPFeatures(...), M).
defaults:
  - /schema/approximator/mlp@_here_
