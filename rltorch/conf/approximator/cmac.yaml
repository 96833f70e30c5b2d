# CMAC: shifted tilings over (theta, thetadot).
defaults:
  - /schema/approximator/cmac@_here_
