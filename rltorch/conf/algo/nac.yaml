# The incremental natural actor-critic (Bhatnagar et al. 2009, Algorithm 3), online: compatible advantage
# critic A_w = psi^T w, actor along w. The critic V(x) is the `approximator` group, the actor h(x) the `actor` group.
# algo.natural_gradient=episodic | lstd: Peters & Schaal's (2008) episodic and LSTD-Q(lambda) forms.
defaults:
  - /schema/algo/nac@_here_
  - override /actor@_global_.actor: mlp
