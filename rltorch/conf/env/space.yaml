# A 2-D spacecraft among planets (rltorch.envs.SpaceEnv, deck 001's planned project): Newtonian
# point-mass gravity, RK4 with 4 substeps of a dt = 0.1 step, actions (thrust in [0, 0.5], turn rate in
# [-pi, pi] rad per time unit), reward progress to the goal - fuel + 10 at the goal - 10 on a crash or
# leaving the map, 400 steps. num_actions: 3 makes the Q-learners' grid {0, 0.25, 0.5} x {-pi, 0, pi}
# (9 actions). layout: a preset of rltorch.envs.space.LAYOUTS (three_planets: start left, goal right,
# the straight line between them through the big planet) or a mapping spelled like the preset:
#   layout: {half_width: 10, planets: [{x: 0, y: 0, radius: 2.5, mu: 4}, ...],
#            start: {low: [-9, -2], high: [-7, 2], speed: 0}, goal: {low: [7, -2], high: [9, 2], radius: 1}}
defaults:
  - /schema/env/env@_here_
name: space
num_envs: 16
num_actions: 3
kwargs:
  layout: three_planets
