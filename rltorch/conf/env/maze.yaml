# Deck 001's 51 x 51 grid maze (4 actions, -1 per step, goal terminal).
defaults:
  - /schema/env/env@_here_
name: maze
num_envs: 8
