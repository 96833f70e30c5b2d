# The env's own dynamics as the model (plants that declare them: pendulum, dc_motor_pendulum): what
# a perfect learned model would give; the reference for model=mlp_ensemble.
defaults:
  - /schema/model/model@_here_
name: exact
