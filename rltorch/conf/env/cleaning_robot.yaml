# The cleaning robot of deck 000 (6 cells, 2 actions).
defaults:
  - /schema/env/env@_here_
name: cleaning_robot
num_envs: 8
max_steps: 20
