# Deck 000's Gaussian-exploration actor-critic, online, with the deck's actor rule (slides 47-52).
# The critic V(x) is the `approximator` group, the actor h(x) the `actor` group.
defaults:
  - /schema/algo/actor_critic@_here_
  - override /actor@_global_.actor: mlp
