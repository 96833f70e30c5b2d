# A learned model of the system (deck 000 slide 57): 5 MLPs of 200 x 200 predicting (z' - z, r) from
# (z, u), trained on the run's own transitions; half of every replayed minibatch imagined from it
# (Dyna, one-step rollouts). For the continuous-action replay learners (algo=actor_critic_replay, sac).
defaults:
  - /schema/model/model@_here_
name: mlp_ensemble
