# @package _global_
# Deck 000's Gaussian-exploration actor-critic (CACLA's actor rule) swinging up the DC-motor
# pendulum (Ts = 5 ms, |u| <= 3 V, gamma 0.98): 15 x 15 fuzzy (triangular) actor h(x) and critic
# V(x) over theta in [-pi, pi] and thetadot in [-20, 20] rad/s (the swing-up stays within it; the
# env's +-15 pi box put 6.7 rad/s between cores), 256 copies from random starts, TD(lambda = 0.95)
# over 4 steps per copy per update, Adam 0.1, sigma 0.5 -> 0.05 of the half-range linearly over
# the 4M env steps. The online learner does not settle: its mean policy swings up from every start
# at some checkpoints and creeps in too slowly at others (seeds 2 and 3 end at 0 %), so the run
# evaluates every 102,400 steps on 16 starts near hanging down (eval.env_kwargs, the eval env's own
# generator) and keeps the policy with the most starts upright at 3 s, then the best return
# (eval.keep_best: checkpoints/best.pt). Measured (scripts/bench_dc_motor_actor_critic.py --seeds
# 0 1 2 3 4, the kept policy on 100 other starts near hanging down, success = |theta| < 0.1 rad
# and |thetadot| < 1 rad/s by 3 s and kept to 5 s): 100 % in each of the 5 seeds.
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
  state_low: [-3.141592653589793, -20.0]
  state_high: [3.141592653589793, 20.0]
approximator:
  num_points: [15, 15]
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
  exploration:
    schedule: linear
    start: 0.5
    end: 0.05
    steps: 4000000
eval:
  every: 102400
  episodes: 16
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
