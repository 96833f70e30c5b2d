# Approximate Q-learning with uniform experience replay (deck 000 slides 36-45).
defaults:
  - /schema/algo/approx_q@_here_
