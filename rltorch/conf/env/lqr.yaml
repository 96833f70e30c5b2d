# A scalar linear-quadratic regulator (rltorch.envs.ScalarLQREnv): x' = a x + b u + noise_std w,
# reward -(q x^2 + r u^2), |u| <= 10, 100 steps, starts x_0 ~ U[-1, 1); closed forms in rltorch.envs.lqr.
# Grid approximators cover the declared box |x| <= 4 and need one entry per dimension
# (actor.num_points=[3], approximator.num_points=[9]).
defaults:
  - /schema/env/env@_here_
name: lqr
num_envs: 16
num_actions: 5
