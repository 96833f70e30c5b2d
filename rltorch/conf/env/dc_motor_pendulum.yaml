# The DC-motor inverted pendulum of deck 000 (swing-up from hanging down, |u| <= 3 V, Ts = 5 ms).
defaults:
  - /schema/env/env@_here_
name: dc_motor_pendulum
num_envs: 8
num_actions: 3
