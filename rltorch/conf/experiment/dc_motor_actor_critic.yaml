# @package _global_
# Deck 000's Gaussian-exploration actor-critic (CACLA's actor rule) swinging up the DC-motor
# pendulum (Ts = 5 ms, |u| <= 3 V, gamma 0.98): 15 x 15 fuzzy (triangular) actor h(x) and critic
# V(x) over theta in [-pi, pi] and thetadot in [-20, 20] rad/s (the swing-up stays within it; the
# env's +-15 pi box put 6.7 rad/s between cores), the cores packed about upright (core_power 1.5
# on both: theta at 0, +-0.17, +-0.48, ... rad, where the even grid's 0.45 rad gap let a clipped
# 3 V core give at most 6.7 V/rad against gravity's 4.0 V/rad; thetadot at 0, +-1.08, +-3.05, ...
# rad/s, so the core next to upright no longer mixes holding with braking an arrival), the actor
# odd (h(-x) = -h(x), so h(0) = 0: no bias to hold the pendulum off upright), 256 copies from
# random starts, TD(lambda = 0.95) over 4 steps per copy per update, Adam 0.1, sigma 0.5 -> 0.1
# of the half-range linearly over the 4M env steps (0.05 left seed 202 holding the pendulum still
# at 0.26 rad; 0.1: 100 % in seed 202 and the ten tuning seeds 10-19). The online learner does not settle (its final
# mean policy swings up in 4 of the 10 tuning seeds), so the run evaluates every 102,400 steps on 64 starts near
# hanging down (eval.env_kwargs, the eval env's own generator) for 5 s (eval.max_steps 1000) and
# keeps the policy with the most starts inside the target set (|theta| < 0.1 rad, |thetadot| < 1
# rad/s) from 3 s to the end (eval.success: held, eval.success_from 600: the judge's rule), then
# the best return (eval.keep_best: checkpoints/best.pt). Tuned on seeds 10-19, judged on 100 starts
# from generator 777 (scripts/bench_dc_motor_actor_critic.py --start-seed 777); the first frozen
# form (thetadot cores even) gave 100 % in 9 of 10 of seeds 100-109 (0 % in seed 101); the second
# (sigma to 0.05): 100 % in 10 of 10 tuning seeds, and on seeds 200-209 (run once after the freeze,
# the benchmark's 100 starts, seed 4242) 100 % in 9 of 10, 0 % in seed 202; this third one is
# judged on seeds 300-309 (docs/actor-critic-demos.md).
defaults:
  - override /env: dc_motor_pendulum
  - override /algo: cacla
  - override /actor: fuzzy
  - override /approximator: fuzzy
experiment: dc_motor_actor_critic
train:
  total_steps: 4000000
env:
  num_envs: 256
  kwargs:
    random_start: true
actor:
  num_points: [15, 15]
  core_power: [1.5, 1.5]
  state_low: [-3.141592653589793, -20.0]
  state_high: [3.141592653589793, 20.0]
approximator:
  num_points: [15, 15]
  core_power: [1.5, 1.5]
  state_low: [-3.141592653589793, -20.0]
  state_high: [3.141592653589793, 20.0]
algo:
  gamma: 0.98
  reward_scale: 0.01
  estimator: td_lambda
  lmbda: 0.95
  frames_per_batch: 1024
  actor_lr: 0.1
  critic_lr: 0.1
  actor_odd: true
  exploration:
    schedule: linear
    start: 0.5
    end: 0.1
    steps: 4000000
eval:
  every: 102400
  episodes: 64
  max_steps: 1000
  success: held
  success_from: 600
  keep_best: true
  env_kwargs:
    random_start: false
    start_spread: [0.2, 1.0]
checkpoint:
  every: 1000000
logger:
  scalars_every: 51200
  histograms_every: 500000
  surfaces_every: 500000
