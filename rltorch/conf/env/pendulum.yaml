# Gymnasium's Pendulum-v1 physics, batched in torch (rltorch.envs.TorchPendulumEnv): reward
# -(theta^2 + 0.1 thetadot^2 + 0.001 u^2), |u| <= 2, 200 steps, random starts.
defaults:
  - /schema/env/env@_here_
name: pendulum
num_envs: 16
num_actions: 5
