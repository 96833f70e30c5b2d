# Local linear models of the system (deck 000 slide 57; Takagi-Sugeno): z' - z = A_i z + B_i u + c_i
# blended by normalised RBFs, 7 per dimension of the env's state box, local quadratic rewards, fitted
# by ridge least squares over every transition of the run; half of every replayed minibatch imagined
# from it (Dyna). Needs an env with a declared state box (pendulum, gym_pendulum, dc_motor_pendulum, lqr).
defaults:
  - /schema/model/local_linear@_here_
name: local_linear
