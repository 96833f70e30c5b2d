# Normalized Gaussian RBFs on the (theta, thetadot) grid, theta periodic.
defaults:
  - /schema/approximator/rbf@_here_
