# Triangular fuzzy partition on the (theta, thetadot) grid.
defaults:
  - /schema/approximator/fuzzy@_here_
