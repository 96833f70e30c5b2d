# @package _global_
# Deck 000 slides 54-56: cascade control of the cart-pole. The env's outer PID loop turns the
# position reference into a pole-angle reference; the online actor-critic learns the inner angle
# loop: CACLA's actor rule, 15 x 15 fuzzy actor h(e, theta_dot) and critic V(e, theta_dot) over the
# angle error and angular velocity, 256 copies, Adam 0.1, sigma 0.3 of the half-range (3 N).
# TD(lambda = 0.9) over each copy's 16 steps of a batch (4096 frames) is what makes it stable: with
# TD(0) every 256 frames the mean policy reached -4 within 50k steps and then fell apart (returns
# -120 to -190 by 600k steps) in every variant tried (Adam 0.03, SGD, sigma 0.1, gamma 0.99, decaying
# sigma, a pessimistic critic init, the deck's Delta-weighted rule); with TD(lambda) 3 of 3 seeds
# reach a mean evaluation return of -3.3 at 1M steps and stay there. The actor is odd by
# construction (algo.actor_odd: h(-e, -theta_dot) = -h(e, theta_dot), as the cart-pole is
# symmetric): without it the learned force was not zero at zero error, so the PD outer loop held
# the cart 0.027-0.032 m short of a 0.5 m step in 2 of 3 seeds; with it h(0) = 0 and the step
# settles exactly (2 %) in 3 of 3 (scripts/bench_cascade.py). A zero-force policy falls within 1 s (about -125).
defaults:
  - override /env: cartpole_cascade
  - override /algo: cacla
  - override /actor: fuzzy
  - override /approximator: fuzzy
experiment: cartpole_cascade
train:
  total_steps: 1000000
env:
  num_envs: 256
algo:
  actor_odd: true
  frames_per_batch: 4096
  estimator: td_lambda
  lmbda: 0.9
  actor_lr: 0.1
  critic_lr: 0.1
  exploration:
    start: 0.3
eval:
  every: 51200
  episodes: 16
checkpoint:
  every: 500000
logger:
  scalars_every: 51200
  histograms_every: 500000
  surfaces_every: 500000
