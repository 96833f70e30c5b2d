"""Action discretization: M grid actions u_1..u_M of a continuous box (deck 000 slide 37).

TorchRL's ``ActionDiscretizer`` samples interval midpoints per dimension (so the bounds, often
the best actions of a saturated controller, are never taken) and exposes one categorical per
dimension. :class:`ActionGrid` instead enumerates the joint grid of ``linspace(low, high, n_d)``
over all dimensions, ends included, as one categorical action in 0..M-1, which is what a Q head
with M outputs needs.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torchrl.data import Bounded, Categorical
from torchrl.envs.transforms import Transform

from rltorch.errors import ConfigError


def action_grid(low, high, num_per_dim: int | Sequence[int]) -> torch.Tensor:
    """The grid points [M, d], M = prod_d n_d, last dimension varying fastest."""
    low = torch.as_tensor(low, dtype=torch.get_default_dtype()).reshape(-1)
    high = torch.as_tensor(high, dtype=torch.get_default_dtype()).reshape(-1)
    counts = [num_per_dim] * low.numel() if isinstance(num_per_dim, int) else list(num_per_dim)
    if len(counts) != low.numel() or any(int(c) < 2 for c in counts):
        raise ConfigError(
            f"num_actions must be an int >= 2 or {low.numel()} such ints (one per action "
            f"dimension), got {num_per_dim}"
        )
    axes = [torch.linspace(float(lo), float(hi), int(c)) for lo, hi, c in zip(low, high, counts)]
    return torch.cartesian_prod(*axes).reshape(-1, low.numel())


class ActionGrid(Transform):
    """Env transform: the agent sends an index j in 0..M-1, the env receives u_j."""

    def __init__(self, num_per_dim: int | Sequence[int], action_key="action"):
        super().__init__(in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.num_per_dim = num_per_dim
        self.action_key = action_key
        self.register_buffer("grid", torch.zeros(0))

    @property
    def num_actions(self) -> int:
        return self.grid.shape[0]

    def transform_input_spec(self, input_spec):
        spec = self.parent.full_action_spec_unbatched[self.action_key]
        if not isinstance(spec, Bounded):
            raise ConfigError(f"ActionGrid needs a bounded continuous action spec, got {type(spec).__name__}")
        self.grid = action_grid(spec.space.low, spec.space.high, self.num_per_dim).to(spec.dtype)
        self._action_shape = spec.shape
        discrete = Categorical(n=self.grid.shape[0], shape=(), device=spec.device)
        batch_size = self.parent.batch_size
        if batch_size:
            discrete = discrete.expand(batch_size)
        input_spec["full_action_spec", self.action_key] = discrete
        return input_spec

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        if self.grid.numel() == 0:
            _ = self.container.full_action_spec
        if action.dtype.is_floating_point:
            raise ConfigError(f"action must be an index in 0..{self.num_actions - 1}, got a float tensor")
        if action.numel() and (int(action.min()) < 0 or int(action.max()) >= self.num_actions):
            raise ConfigError(f"action must be in 0..{self.num_actions - 1}, got {action.tolist()}")
        return self.grid[action].reshape(action.shape + self._action_shape)
