# @package _global_
# Deck 000's DC-motor pendulum swing-up (gamma 0.98, 600 steps of 5 ms from hanging down, |u| <= 3 V).
defaults:
  - override /env: dc_motor_pendulum
experiment: dc_motor_swingup
train:
  total_steps: 100000
algo:
  gamma: 0.98
  reward_scale: 0.01
env:
  kwargs:
    random_start: true
