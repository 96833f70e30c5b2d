"""What the batched pure-torch envs share (pendulums, cart-pole, the cascade): argument checks, a
generator seeded by ``set_seed``, and the specs of a bounded 1-D control input, a scalar reward and
done / terminated / truncated flags."""

from __future__ import annotations

import torch
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rltorch.errors import ConfigError

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


def _as_batch_size(batch_size) -> torch.Size:
    if isinstance(batch_size, bool):
        raise ConfigError(f"batch_size must be an int or a shape of ints >= 1, got {batch_size!r}")
    if isinstance(batch_size, int):
        batch_size = (batch_size,)
    try:
        dims = tuple(int(d) for d in batch_size)
    except TypeError:
        raise ConfigError(f"batch_size must be an int or a shape of ints >= 1, got {batch_size!r}") from None
    if any(d < 1 for d in dims):
        raise ConfigError(f"batch_size must be an int or a shape of ints >= 1, got {batch_size!r}")
    return torch.Size(dims)


def _as_dtype(dtype) -> torch.dtype:
    if isinstance(dtype, str):
        dtype = _DTYPES.get(dtype.removeprefix("torch."), dtype)
    if dtype not in _DTYPES.values():
        raise ConfigError(f"dtype={dtype!r} is not one of {sorted(_DTYPES)}")
    return dtype


def _as_max_steps(max_steps) -> int:
    if isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 1:
        raise ConfigError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    return int(max_steps)


class BatchedTorchEnv(EnvBase):
    """Base of the batched pure-torch envs: ``self.rng`` seeded by ``set_seed``, shared specs."""

    rng: torch.Generator
    dtype: torch.dtype

    def _set_seed(self, seed: int | None) -> None:
        """Seeds the env's generator; ``None`` draws a seed from torch's global generator."""
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_())
        self.rng.manual_seed(int(seed))

    def _set_control_specs(self, bound: float) -> None:
        """action in [-bound, bound] (one value per copy), a scalar reward, the three done flags."""
        shape = self.batch_size
        self.action_spec = Bounded(-bound, bound, shape=(*shape, 1), dtype=self.dtype, device=self.device)
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=self.dtype, device=self.device)
        self.done_spec = Composite(
            {
                key: Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=self.device)
                for key in ("done", "terminated", "truncated")
            },
            shape=shape,
        )
