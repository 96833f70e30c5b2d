"""Atomic, pickle-free checkpoints: ``<run_dir>/checkpoints/step_<env_steps>.pt``.

A checkpoint is a plain nested dict of tensors, numbers, strings and lists, written to a temp
file in the same directory, fsynced, then ``os.replace``d into place (a kill mid-write leaves the
previous checkpoint intact), and read back with ``torch.load(weights_only=True)``, which never
unpickles arbitrary objects. A truncated or foreign file raises :class:`ConfigError` naming it.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import torch

from rltorch.errors import ConfigError
from rltorch.training.rundir import atomic_write

FORMAT = "rltorch.training.checkpoint"
VERSION = 4  # 2: the algorithm's state under "algorithm", the config fingerprint; 3: replay actor-critic targets as modules; 4: the fingerprint from the schemas' state keys
REQUIRED = ("counters", "fingerprint", "algorithm", "rng")
_NAME = re.compile(r"^step_(\d+)\.pt$")
BEST_FILE = "best.pt"  # eval.keep_best: the best-evaluated policy (modules only), beside the step checkpoints


def checkpoint_path(directory: Path, env_steps: int) -> Path:
    return Path(directory) / f"step_{int(env_steps):010d}.pt"


def list_checkpoints(directory: Path) -> list[Path]:
    """Checkpoint files of a directory, oldest first (by env step in the name)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in directory.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(directory: Path) -> Path | None:
    found = list_checkpoints(directory)
    return found[-1] if found else None


def save_checkpoint(path: Path, state: dict) -> Path:
    """Writes ``state`` (plus format tags) atomically to ``path``."""
    payload = {"format": FORMAT, "version": VERSION, **state}
    return atomic_write(Path(path), lambda file: torch.save(payload, file))


def load_checkpoint(path: Path) -> dict:
    """Reads a checkpoint written by :func:`save_checkpoint`; anything else is a ConfigError."""
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ConfigError(f"checkpoint {path} does not exist") from None
    except pickle.UnpicklingError:
        raise ConfigError(
            f"checkpoint {path} is unreadable: it holds objects other than tensors and plain data, so it "
            f"is not an rltorch checkpoint (nothing in it was run)"
        ) from None
    except Exception as error:
        raise ConfigError(
            f"checkpoint {path} is unreadable (truncated, corrupt or not an rltorch checkpoint): "
            f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
        ) from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ConfigError(
            f"checkpoint {path} is not an rltorch training checkpoint (no format tag {FORMAT!r})"
        )
    if state.get("version") != VERSION:
        raise ConfigError(
            f"checkpoint {path} has version {state.get('version')!r}; this rltorch reads {VERSION}"
        )
    missing = [key for key in REQUIRED if key not in state]
    if missing:
        raise ConfigError(
            f"checkpoint {path} is not a complete rltorch training checkpoint (no {missing[0]!r})"
        )
    return state


def prune_checkpoints(directory: Path, keep: int) -> None:
    """Deletes all but the newest ``keep`` checkpoints (keep >= 1)."""
    for old in list_checkpoints(directory)[: -max(int(keep), 1)]:
        old.unlink(missing_ok=True)
