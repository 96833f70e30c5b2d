"""Algorithms: each turns a config into an :class:`~rltorch.algorithms.base.Algorithm` the loop runs.

``build_algorithm(cfg, info)`` imports only the module of ``cfg.algo.name`` (a Q-learning run never
imports the actor-critic's TorchRL losses). The schemas live apart, torch-free, in
:mod:`rltorch.training.config`.
"""

from __future__ import annotations

import importlib

from rltorch.errors import ConfigError

ALGORITHMS: dict[str, str] = {
    "approx_q": "rltorch.algorithms.approx_q:ApproxQ",
    "actor_critic": "rltorch.algorithms.actor_critic:ActorCritic",
    "actor_critic_replay": "rltorch.algorithms.actor_critic_replay:ReplayActorCritic",
    "fuzzy_q_iteration": "rltorch.algorithms.fuzzy_q_iteration:FuzzyQIteration",
}


def algorithm_class(name: str):
    """The class registered under ``name``; an unknown name lists the known ones."""
    if name not in ALGORITHMS:
        raise ConfigError(f"algo.name={name!r} is unknown; available: {sorted(ALGORITHMS)}")
    module, _, attribute = ALGORITHMS[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def build_algorithm(cfg, info):
    """The algorithm of ``cfg.algo`` for an env described by ``info``."""
    return algorithm_class(cfg.algo.name)(cfg, info)


__all__ = ["ALGORITHMS", "algorithm_class", "build_algorithm"]
