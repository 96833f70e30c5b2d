# The replay form of the actor-critic: Q-critic Q(x, u), actor along dQ/du (TorchRL's TD3Loss or DDPGLoss).
defaults:
  - /schema/algo/actor_critic_replay@_here_
  - override /actor@_global_.actor: mlp
