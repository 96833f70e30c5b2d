# Gymnasium's own Pendulum-v1 through TorchRL's GymWrapper (a SyncVectorEnv of num_envs copies).
defaults:
  - /schema/env/env@_here_
name: gym_pendulum
num_envs: 16
num_actions: 5
kwargs:
  vectorization: sync
