# Gymnasium's CartPole-v1 physics, batched in torch (rltorch.envs.CartPoleEnv): a continuous force
# |F| <= 10 N, +1 per step, terminated at |x| > 2.4 or |theta| > 12 deg, 500 steps.
# num_actions: 2 makes the action grid {-10, +10} N, CartPole-v1's own two actions.
defaults:
  - /schema/env/env@_here_
name: cartpole
num_envs: 16
num_actions: 2
