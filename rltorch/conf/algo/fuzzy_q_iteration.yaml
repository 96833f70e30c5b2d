# Fuzzy Q-iteration (deck 000 slides 22, 38-40): plans with the env's model on approximator=fuzzy.
defaults:
  - /schema/algo/fuzzy_q_iteration@_here_
