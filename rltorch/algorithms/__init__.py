"""Algorithms: each turns a config into an :class:`~rltorch.algorithms.base.Algorithm` the trainer runs.

The registry is :data:`~rltorch.algorithms.schemas.ALGORITHMS` (name -> schema -> lazy
``module:Class``), torch-free; ``algorithm_class(name)`` imports only the module of that one
algorithm (a Q-learning run never imports the actor-critic's TorchRL losses).
"""

from __future__ import annotations

import importlib

from rltorch.algorithms.schemas import ALGORITHMS, AlgorithmEntry, algorithm
from rltorch.errors import ConfigError


def algorithm_class(name: str):
    """The class registered under ``name``; an unknown name lists the known ones."""
    if name not in ALGORITHMS:
        raise ConfigError(f"algo.name={name!r} is unknown; available: {sorted(ALGORITHMS)}")
    module, _, attribute = ALGORITHMS[name].target.partition(":")
    return getattr(importlib.import_module(module), attribute)


def build_algorithm(cfg, info):
    """The algorithm of ``cfg.algo`` for an env described by ``info``."""
    return algorithm_class(cfg.algo.name)(cfg, info)


__all__ = ["ALGORITHMS", "AlgorithmEntry", "algorithm", "algorithm_class", "build_algorithm"]
