# The online actor-critic with CACLA's actor rule: move h(x) toward u only where Delta > 0.
defaults:
  - /schema/algo/actor_critic@_here_
  - override /actor@_global_.actor: mlp
actor_rule: cacla
