"""A run's saved state: the config fingerprint, restoring checkpoints and policies, ``load_run``,
and which evaluation is the best."""

from __future__ import annotations

import math
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from rltorch.algorithms import ALGORITHMS, algorithm_class
from rltorch.errors import ConfigError
from rltorch.settings import state_keys
from rltorch.training import checkpoint as ckpt
from rltorch.training.config import typed_config
from rltorch.training.metrics import Counters
from rltorch.training.parts import Parts, build_parts
from rltorch.training.rundir import CHECKPOINT_DIR, CONFIG_FILE, read_run_config


def fingerprint(cfg) -> dict[str, object]:
    """The config values that shape a run's saved state: every ``env``, ``approximator`` and
    ``actor`` key, and the algorithm's keys declared ``state=True`` in its schema (optimizer kinds,
    buffer size, update rule...)."""
    from rltorch.training.logging import flatten_config

    if cfg.algo.name not in ALGORITHMS:
        algorithm_class(cfg.algo.name)  # the ConfigError listing the registered ones
    keys = ("name", *state_keys(ALGORITHMS[cfg.algo.name].schema))
    flat = {f"algo.{key}": OmegaConf.select(cfg.algo, key) for key in keys}
    groups = {"env": cfg.env, "approximator": cfg.approximator, "actor": cfg.get("actor")}
    if cfg.get("model") is not None:  # absent from the fingerprints of runs without a model
        groups["model"] = cfg.model
    for group, node in groups.items():
        if node is None:
            flat[group] = None
            continue
        flat.update({f"{group}.{key}": value for key, value in flatten_config(node).items()})
    return {
        key: value if isinstance(value, bool | int | float | str | type(None)) else str(value)
        for key, value in flat.items()
    }


def _check_fingerprint(state: dict, path: Path, cfg) -> None:
    saved, current = state["fingerprint"], fingerprint(cfg)
    for key in sorted(set(saved) | set(current)):
        if saved.get(key, "<absent>") != current.get(key, "<absent>"):
            raise ConfigError(
                f"checkpoint {path} belongs to another run: it was written with {key}="
                f"{saved.get(key, '<absent>')!r}, this run has {key}={current.get(key, '<absent>')!r}"
            )


def _mismatch(path: Path, error: Exception) -> ConfigError:
    return ConfigError(
        f"checkpoint {path} does not match this run's config ({type(error).__name__}: "
        f"{str(error).splitlines()[0] if str(error) else ''})"
    )


def restore(parts: Parts, state: dict, path: Path, cfg) -> tuple[Counters, list[dict]]:
    """Loads a checkpoint's state into freshly built parts.

    A checkpoint written under another config (its :func:`fingerprint` differs) is refused
    naming the first differing key; a mismatch found while loading is a ConfigError naming the file.
    """
    _check_fingerprint(state, path, cfg)
    try:
        parts.algorithm.load_checkpoint_state(state["algorithm"])
        torch.set_rng_state(state["rng"]["torch"])
        counters = Counters(**state["counters"])
    except (KeyError, RuntimeError, ValueError, TypeError) as error:
        raise _mismatch(path, error) from None
    return counters, list(state.get("eval_history", []))


def restore_policy(parts: Parts, state: dict, path: Path, cfg) -> dict:
    """Loads a policy file's networks (``best.pt``: modules, no optimizer or replay state) into
    freshly built parts; returns the evaluation it was saved for."""
    _check_fingerprint(state, path, cfg)
    try:
        parts.algorithm.load_state_dict(state["algorithm"]["modules"])
    except (KeyError, RuntimeError, ValueError, TypeError) as error:
        raise _mismatch(path, error) from None
    return dict(state.get("eval", {}))


def load_run_config(run_dir: str | Path) -> DictConfig:
    """The config a run directory was started with (``<run_dir>/config.yaml``), typed by the schemas."""
    path = Path(run_dir) / CONFIG_FILE
    return typed_config(read_run_config(path), str(path))


def load_run(run_dir: str | Path, *, best: bool = False) -> tuple[DictConfig, Parts]:
    """A run directory's config and its parts restored from the newest checkpoint (for notebooks);
    ``best``: the best-evaluated policy instead (``checkpoints/best.pt`` of ``eval.keep_best``)."""
    cfg = load_run_config(run_dir)
    directory = Path(run_dir) / CHECKPOINT_DIR
    path = directory / ckpt.BEST_FILE if best else ckpt.latest_checkpoint(directory)
    if path is None or not path.is_file():
        what = f"no {ckpt.BEST_FILE} (was it trained with eval.keep_best=true?)" if best else "no checkpoint"
        raise ConfigError(f"{run_dir} holds {what}")
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    state = ckpt.load_checkpoint(path)
    if best:
        restore_policy(parts, state, path, cfg)
    else:
        restore(parts, state, path, cfg)
    return cfg, parts


def eval_score(entry: dict) -> tuple[float, float]:
    """What ``eval.keep_best`` maximises: the success rate where the env has one, then the mean return."""
    success = entry.get("success_rate")
    return (-math.inf if success is None else float(success), float(entry["return_mean"]))


def best_eval(eval_history: list[dict]) -> dict | None:
    """The first evaluation with the highest :func:`eval_score` (NaN returns never win)."""
    best = None
    for entry in eval_history:
        if math.isfinite(entry["return_mean"]) and (best is None or eval_score(entry) > eval_score(best)):
            best = entry
    return best
