"""The training app, in small rooms: ``app`` (train), ``trainer`` (the loop), ``hooks`` (periodic
work), ``collectors``, ``metrics``, ``media``, ``state`` (fingerprint, restore, load_run), ``rundir``
(lock, atomic writes), ``config`` (typed configs), ``builders``, ``evaluation``, ``logging``.

``train(cfg, run_dir)`` runs one experiment and returns its summary; ``compose_config`` builds a
config from ``rltorch/conf/`` with Hydra's compose API (for notebooks, tests and benchmarks).

Importing this package imports no torch: ``train``, ``load_run``, ``load_run_config`` and
``surface_figure`` load their modules (and torch, TorchRL) on first use, so ``scripts/train.py --help``
and composition errors answer at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import OmegaConf

from rltorch.training.config import Config, register_configs

CONFIG_DIR = Path(__file__).resolve().parents[1] / "conf"  # rltorch/conf, shipped in the package
_LAZY = {  # name -> the module that defines it (imports torch and TorchRL on first use)
    "train": "rltorch.training.app",
    "load_run": "rltorch.training.state",
    "load_run_config": "rltorch.training.state",
    "surface_figure": "rltorch.training.media",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rltorch.training' has no attribute {name!r}")


def _run_dir(resume, default):
    return resume if resume else default


def _hydra_subdir(resume):
    return None if resume else ".hydra"


def register_resolvers() -> None:
    """``rltorch_run_dir`` (a resumed run keeps its directory) and ``rltorch_hydra_subdir``."""
    if not OmegaConf.has_resolver("rltorch_run_dir"):
        OmegaConf.register_new_resolver("rltorch_run_dir", _run_dir)
    if not OmegaConf.has_resolver("rltorch_hydra_subdir"):
        OmegaConf.register_new_resolver("rltorch_hydra_subdir", _hydra_subdir)


_COMPOSER: dict = {}  # the config directory and the Hydra instance compose_config initialised


def compose_config(overrides: Sequence[str] = (), *, return_hydra_config: bool = False, config_dir=None):
    """The composed config of ``scripts/train.py`` with ``overrides`` (Hydra's compose API).

    Hydra is initialised on ``config_dir`` once and reused by later calls on the same directory
    (a quarter of each call's time); another directory, or a Hydra app that ran in between,
    initialises it again."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_configs()
    register_resolvers()
    directory = str(config_dir or CONFIG_DIR)
    hydra = GlobalHydra.instance()
    if (
        not hydra.is_initialized()
        or _COMPOSER.get("dir") != directory
        or _COMPOSER.get("hydra") is not hydra.hydra
    ):
        hydra.clear()
        initialize_config_dir(config_dir=directory, version_base="1.3")  # left initialised for the next call
        _COMPOSER.update(dir=directory, hydra=hydra.hydra)
    return compose("config", overrides=list(overrides), return_hydra_config=return_hydra_config)


__all__ = [
    "CONFIG_DIR",
    "Config",
    "compose_config",
    "load_run",
    "load_run_config",
    "register_configs",
    "register_resolvers",
    "surface_figure",
    "train",
]
