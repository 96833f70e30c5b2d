"""A batched TorchRL environment over any :class:`~rltorch.mdp.FiniteMDP`.

Keys: ``state`` (the index, long), ``observation`` (the MDP's observation of the state, float,
e.g. the cell of the robot or (x, y) in the maze), ``action`` (index), ``reward`` [1],
``done``/``terminated``/``truncated`` [1]. N copies step in one tensor op; each resets to a
start state drawn uniformly from ``mdp.start_states`` (all nonterminal states by default).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rltorch.envs.snapshot import GeneratorEnv
from rltorch.envs.spec import EnvCapabilities, StateSpace
from rltorch.errors import ConfigError, check_action_index
from rltorch.mdp import FiniteMDP


class FiniteMDPEnv(GeneratorEnv, EnvBase):
    """N independent copies of a finite MDP, sampled from its transition model."""

    def __init__(
        self,
        mdp: FiniteMDP,
        observations: torch.Tensor | None = None,
        batch_size=(),
        max_steps: int | None = None,
        seed: int | None = None,
    ):
        batch_size = torch.Size([batch_size] if isinstance(batch_size, int) else batch_size)
        super().__init__(batch_size=batch_size)
        self.mdp = mdp
        if observations is None:
            observations = torch.arange(mdp.num_states, dtype=torch.get_default_dtype()).unsqueeze(-1)
        if observations.ndim != 2 or observations.shape[0] != mdp.num_states:
            raise ConfigError(
                f"observations must have shape [{mdp.num_states}, d], got {tuple(observations.shape)}"
            )
        if max_steps is not None and int(max_steps) < 1:
            raise ConfigError(f"max_steps must be >= 1 or None, got {max_steps}")
        self.observations = observations.float()
        self.max_steps = max_steps
        starts = mdp.start_states
        self.start_states = torch.nonzero(mdp.nonterminal).squeeze(-1) if starts is None else starts.long()
        self.rng = torch.Generator()
        self.rng.manual_seed(0 if seed is None else int(seed))
        shape = self.batch_size
        self.observation_spec = Composite(
            state=Categorical(n=mdp.num_states, shape=shape, dtype=torch.long),
            observation=Unbounded(shape=shape + (self.observations.shape[1],), dtype=torch.float32),
            step_count=Unbounded(shape=shape + (1,), dtype=torch.long),
            shape=shape,
        )
        self.action_spec = Categorical(n=mdp.num_actions, shape=shape, dtype=torch.long)
        self.reward_spec = Unbounded(shape=shape + (1,), dtype=torch.float32)
        self.done_spec = Composite(
            done=Categorical(n=2, shape=shape + (1,), dtype=torch.bool),
            terminated=Categorical(n=2, shape=shape + (1,), dtype=torch.bool),
            truncated=Categorical(n=2, shape=shape + (1,), dtype=torch.bool),
            shape=shape,
        )

    def capabilities(self) -> EnvCapabilities:
        """The exact model ``mdp``; the state box is the observations' bounding box, widened by 0.5
        (a grid cell around every integer coordinate); snapshots; ``max_steps``."""
        observations = self.observations
        pad = 0.5 * torch.ones(observations.shape[-1])
        state = StateSpace(
            observations.min(0).values - pad,
            observations.max(0).values + pad,
            (),
            tuple(f"x{i}" for i in range(observations.shape[-1])),
            nn.Identity(),
            None,
        )
        return EnvCapabilities(state=state, mdp=self.mdp, can_snapshot=True, episode_steps=self.max_steps)

    def _set_seed(self, seed: int | None):
        self.rng.manual_seed(0 if seed is None else int(seed))

    def _observe(self, state, step_count, **extra) -> TensorDict:
        return TensorDict(
            state=state,
            observation=self.observations[state],
            step_count=step_count,
            **extra,
            batch_size=self.batch_size,
        )

    _supports_set_state = True

    def _reset(
        self, tensordict: TensorDictBase | None = None, set_state: bool = False, **kwargs
    ) -> TensorDictBase:
        """Fresh starts for every copy (TorchRL merges them where ``_reset`` is set).

        ``reset(TensorDict(state=...), set_state=True)`` starts the copies in given states.
        """
        if set_state and tensordict is not None and "state" in tensordict:
            state = tensordict.get("state").long().reshape(self.batch_size)
            if int(state.min()) < 0 or int(state.max()) >= self.mdp.num_states:
                raise ConfigError(f"state must be in 0..{self.mdp.num_states - 1}")
        else:
            draw = torch.randint(len(self.start_states), self.batch_size, generator=self.rng)
            state = self.start_states[draw]
        step_count = torch.zeros(self.batch_size + (1,), dtype=torch.long)
        done = self.mdp.terminal[state].unsqueeze(-1)
        return self._observe(
            state, step_count, done=done, terminated=done.clone(), truncated=torch.zeros_like(done)
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = tensordict.get("state")
        action = tensordict.get("action").reshape(self.batch_size)
        check_action_index(action, self.mdp.num_actions)
        next_state, reward, terminated = self.mdp.sample(state, action, generator=self.rng)
        step_count = tensordict.get("step_count") + 1
        terminated = terminated.unsqueeze(-1)
        truncated = torch.zeros_like(terminated)
        if self.max_steps is not None:
            truncated = (step_count >= self.max_steps) & ~terminated
        return self._observe(
            next_state,
            step_count,
            reward=reward.float().unsqueeze(-1),
            done=terminated | truncated,
            terminated=terminated,
            truncated=truncated,
        )
