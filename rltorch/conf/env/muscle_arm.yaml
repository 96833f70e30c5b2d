# A planar two-link arm, each joint pulled by two antagonistic McKibben muscles (rltorch.envs.MuscleArmEnv,
# deck 001's planned project): actions the 4 pressure commands in [0, 5] bar (first-order lag, tau = 0.1 s),
# Chou & Hannaford's muscle force times a force-velocity factor, rigid-body links under gravity with joint
# friction (RK4, 4 substeps of a dt = 0.05 s step). Task: reach a random target and hold it within 2 cm for
# 1 s; reward -10 |e - target| (m) - 0.02 sum of the pressures (bar), 100 steps (5 s), never terminates.
# kwargs: any constructor argument of MuscleArmEnv (moment_arms, joint_limits, link_masses, friction,
# thread_length, turns, muscle_length, target_low / target_high, tolerance, hold_time, ...), checked with
# one ConfigError naming the key.
defaults:
  - /schema/env/env@_here_
name: muscle_arm
num_envs: 16
num_actions: 3
