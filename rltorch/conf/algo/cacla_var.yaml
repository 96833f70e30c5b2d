# The online actor-critic with CACLA+Var: repeat the CACLA step ceil(Delta / sqrt(var)) times.
defaults:
  - /schema/algo/actor_critic@_here_
  - override /actor@_global_.actor: mlp
actor_rule: cacla_var
