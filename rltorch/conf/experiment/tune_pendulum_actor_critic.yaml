# @package _global_
# Hydra's Optuna sweeper (pip install -c constraints.txt -e .[sweep]) tuning the online actor-critic
# (experiment=pendulum_actor_critic) on a short budget: TPE over the two step sizes and the
# exploration width, each trial judged at its end on 20 unseen start states (judge.seed 50,000,
# never eval.seed); the objective is summary.json's judged.return_mean, maximized.
#   rltorch-train -m experiment=tune_pendulum_actor_critic            # 16 trials, one at a time
#   rltorch-train -m experiment=tune_pendulum_actor_critic hydra.sweeper.n_trials=40 hydra.sweeper.n_jobs=2
# The best trial: <sweep dir>/optimization_results.yaml (best_params, best_value); every trial is a
# run directory <sweep dir>/<n>/ that rltorch-report and rltorch-judge read.
defaults:
  - pendulum_actor_critic
  - override /hydra/sweeper: optuna
experiment: tune_pendulum_actor_critic
objective: judged.return_mean
judge:
  episodes: 20
train:
  total_steps: 409600
logger:
  tensorboard: true
  video: false
hydra:
  sweeper:
    direction: maximize
    study_name: tune_pendulum_actor_critic
    n_trials: 16
    n_jobs: 1
    sampler:
      seed: 0
    params:
      algo.actor_lr: tag(log, interval(0.01, 0.5))
      algo.critic_lr: tag(log, interval(0.01, 0.5))
      algo.exploration.start: interval(0.2, 1.0)
