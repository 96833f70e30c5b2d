"""One clear error per bad input: each check names the argument and what is allowed."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch stays unimported until a tensor is checked: config errors answer fast
    import torch


class ConfigError(ValueError):
    """A bad argument or config value; the message names the field and the allowed values."""


def check_discount(gamma, name: str = "gamma") -> float:
    """A discount factor must lie in [0, 1]."""
    value = float(gamma)
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"{name} must be in [0, 1], got {gamma!r}")
    return value


def check_positive(value, name: str) -> float:
    """A learning rate, a width, a step size: strictly positive."""
    number = float(value)
    if not number > 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return number


def check_probability(value, name: str) -> float:
    number = float(value)
    if not 0.0 <= number <= 1.0:
        raise ConfigError(f"{name} must be in [0, 1], got {value!r}")
    return number


def check_choice(value, name: str, allowed: Iterable[str]) -> str:
    allowed = list(allowed)
    if value not in allowed:
        raise ConfigError(f"{name}={value!r} is not one of {allowed}")
    return value


def check_last_dim(tensor: torch.Tensor, size: int, name: str) -> None:
    if tensor.shape[-1:] != (size,):
        raise ConfigError(f"{name} must have last dimension {size}, got shape {tuple(tensor.shape)}")


def check_action_index(action: torch.Tensor, num_actions: int, name: str = "action") -> None:
    import torch

    if action.dtype.is_floating_point or action.dtype == torch.bool:
        raise ConfigError(f"{name} must be an integer index tensor, got dtype {action.dtype}")
    if action.numel() and (int(action.min()) < 0 or int(action.max()) >= num_actions):
        raise ConfigError(
            f"{name} must be in 0..{num_actions - 1}, got values in "
            f"[{int(action.min())}, {int(action.max())}]"
        )


def check_finite_action(action: torch.Tensor, name: str = "action") -> torch.Tensor:
    """A continuous action handed to an env: every entry finite (a NaN would silently poison the state)."""
    import torch

    if not bool(torch.isfinite(action).all()):
        raise ConfigError(
            f"{name} must be finite, got {action[~torch.isfinite(action)][:3].tolist()} among the copies"
        )
    return action


def check_nonnegative(value, name: str) -> float:
    """An exploration std, a step count: zero or more."""
    number = float(value)
    if not number >= 0.0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")
    return number


def check_number(value, name: str, *, low: float | None = None, strict: bool = False) -> float:
    """An env parameter read from a layout or config: a finite int or float (not a bool, not a
    string), ``> low`` when ``strict`` else ``>= low``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if strict else value < low):
        raise ConfigError(f"{name} must be {'>' if strict else '>='} {low}, got {value!r}")
    return float(value)


def check_integer(value, name: str, *, low: int, what: str = "") -> int:
    """An env parameter that counts something (substeps, pixels): an int (not a bool) >= ``low``;
    the error reads ``{name} must be an integer >= {low}{what}``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{name} must be an integer >= {low}{what}, got {value!r}")
    return value
