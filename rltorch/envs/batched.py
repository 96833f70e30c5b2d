"""What the batched pure-torch envs share (pendulums, cart-pole, the cascade, LQR, space, the muscle
arm): argument checks, a generator seeded by ``set_seed``, the reset and step outputs, and the specs
of a bounded 1-D control input or of a goal-reaching env's boxes, a scalar reward and done /
terminated / truncated flags."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rltorch.envs.snapshot import GeneratorEnv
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


class BatchedTorchEnv(GeneratorEnv, EnvBase):
    """Base of the batched pure-torch envs: ``self.rng`` seeded by ``set_seed`` (and saved by
    ``snapshot``), shared specs, and the reset of a physical ``state`` (fresh draws, or a given
    state with ``set_state``)."""

    rng: torch.Generator
    dtype: torch.dtype
    state_dim: int  # size of the physical state (the plants set it)

    def _initial_state(self) -> torch.Tensor:
        raise NotImplementedError

    def _given_state(self, state: torch.Tensor) -> torch.Tensor:
        """A state handed to ``reset`` with ``set_state`` as the env holds it (e.g. angles wrapped)."""
        return state

    def _reset_state(self, tensordict: TensorDictBase | None, set_state) -> torch.Tensor:
        """The state after a (partial) reset: the given ``state`` when one is passed (unless
        ``set_state=False``), else fresh draws where ``_reset`` is set and the old state elsewhere."""
        shape = self.batch_size
        mask = None if tensordict is None else tensordict.get("_reset", None)
        old_state = None if tensordict is None else tensordict.get("state", None)
        if old_state is not None and set_state is not False:
            if old_state.shape != (*shape, self.state_dim):
                raise ConfigError(
                    f"state must have shape {(*shape, self.state_dim)}, got {tuple(old_state.shape)}"
                )
            return self._given_state(old_state.to(device=self.device, dtype=self.dtype))
        state = self._initial_state()
        if mask is not None and old_state is not None:
            state = torch.where(mask.reshape(*shape, 1), state, old_state.to(self.dtype))
        return state

    def _reset_output(self, tensordict: TensorDictBase | None, **entries: torch.Tensor) -> TensorDictBase:
        """``entries`` with ``step_count`` (zero where reset, kept elsewhere) and cleared done flags."""
        shape = self.batch_size
        count = torch.zeros((*shape, 1), dtype=torch.int64, device=self.device)
        if tensordict is not None:
            mask, old_count = tensordict.get("_reset", None), tensordict.get("step_count", None)
            if mask is not None and old_count is not None:
                count = torch.where(mask.reshape(*shape, 1), count, old_count)
        done = torch.zeros((*shape, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                **entries,
                "step_count": count,
                "done": done,
                "terminated": done.clone(),
                "truncated": done.clone(),
            },
            batch_size=shape,
            device=self.device,
        )

    def _step_output(
        self, tensordict: TensorDictBase, *, terminated: torch.Tensor | None = None, **entries: torch.Tensor
    ) -> TensorDictBase:
        """``entries`` after a step: ``step_count`` + 1, truncated at ``max_steps``, terminated where
        given (a plant that never terminates: nowhere), done = terminated | truncated."""
        count = tensordict.get("step_count") + 1
        truncated = count >= self.max_steps
        terminated = torch.zeros_like(truncated) if terminated is None else terminated
        return TensorDict(
            {
                **entries,
                "step_count": count,
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=tensordict.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        """Seeds the env's generator; ``None`` draws a seed from torch's global generator."""
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_())
        self.rng.manual_seed(int(seed))

    def _set_control_specs(self, bound: float) -> None:
        """action in [-bound, bound] (one value per copy), a scalar reward, the three done flags."""
        shape = self.batch_size
        self.action_spec = Bounded(-bound, bound, shape=(*shape, 1), dtype=self.dtype, device=self.device)
        self._set_reward_and_done_specs()

    def _set_box_specs(self, observation, state, action) -> None:
        """Specs of a goal-reaching env from its boxes, each a (low [d], high [d]) pair: the
        observation with an ``is_success`` flag, the physical ``state`` and ``step_count`` (also the
        state spec, for exact resets), the action, a scalar reward and the three done flags."""
        shape = self.batch_size

        def box(low, high, device=None):
            size = low.shape[-1]
            return Bounded(
                low.cpu().expand(*shape, size),
                high.cpu().expand(*shape, size),
                shape=(*shape, size),
                dtype=self.dtype,
                device=device,
            )

        def state_entries():
            return {
                "state": box(*state),
                "step_count": Unbounded(shape=(*shape, 1), dtype=torch.int64, device=self.device),
            }

        self.observation_spec = Composite(
            observation=box(*observation),
            is_success=Binary(n=1, shape=(*shape, 1), dtype=torch.bool, device=self.device),
            **state_entries(),
            shape=shape,
        ).to(self.device)
        self.state_spec = Composite(**state_entries(), shape=shape).to(self.device)
        self.action_spec = box(*action, device=self.device)
        self._set_reward_and_done_specs()

    def _set_reward_and_done_specs(self) -> None:
        shape = self.batch_size
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=self.dtype, device=self.device)
        self.done_spec = Composite(
            {
                key: Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=self.device)
                for key in ("done", "terminated", "truncated")
            },
            shape=shape,
        )
