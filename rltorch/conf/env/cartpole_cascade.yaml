# Cascade control of the cart-pole (rltorch.envs.CascadeCartPoleEnv, deck 000 slides 54-56): an
# outer PID on the cart position turns a piecewise-constant position reference (a new draw in
# [-1, 1] m every 5 s) into a pole-angle reference (clipped to +-0.1 rad); the agent is the inner
# loop: it sees [theta - theta_ref, theta_dot] and pushes with |F| <= 10 N. Reward
# -(10 e^2 + 0.5 theta_dot^2 + 0.1 (F / 10)^2), -100 more when the cart leaves the track (|x| > 2.4)
# or |theta| > 0.4 rad; 1000 steps = 20 s. Constructor arguments (PID gains kp / ki / kd,
# theta_ref_max, reference_range, reference_period, reward_weights, termination_penalty,
# theta_threshold, force_max) go under env.kwargs.
defaults:
  - /schema/env/env@_here_
name: cartpole_cascade
num_envs: 16
num_actions: 5
