"""Exploration as TorchRL policy modules: epsilon-greedy (deck 000 slide 27) and Gaussian (slide 50).

With probability eps_k the action is drawn uniformly from the M discrete actions, otherwise it
is the greedy argmax_u Q(x, u) that ``QValueModule`` wrote. eps_k follows one of the schedules
of :class:`rltorch.exploration.EpsilonSchedule` (constant, linear, exponential, glie) over env
steps k; k lives in a buffer, so it is part of ``state_dict()`` and a resumed run continues the
same schedule.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from rltorch.choices import SCHEDULES
from rltorch.errors import ConfigError
from rltorch.exploration import EpsilonSchedule

__all__ = ["SCHEDULES", "EpsilonGreedy", "GaussianExploration"]


class EpsilonGreedy(TensorDictModuleBase):
    """Replaces ``action`` by a uniform index in 0..M-1 with probability eps_k.

    Explores only under TorchRL's ``ExplorationType.RANDOM`` (what collectors use), so the same
    policy acts greedily inside ``set_exploration_type(DETERMINISTIC)``. Call :meth:`step` with
    the number of env steps taken to advance the schedule. Writes the current eps to ``epsilon``.
    """

    def __init__(self, num_actions: int, schedule: EpsilonSchedule, action_key: str = "action"):
        super().__init__()
        if int(num_actions) < 1:
            raise ConfigError(f"num_actions must be >= 1, got {num_actions}")
        self.num_actions = int(num_actions)
        self.schedule = schedule
        self.action_key = action_key
        self.in_keys = [action_key]
        self.out_keys = [action_key, "epsilon"]
        self.register_buffer("env_steps", torch.zeros((), dtype=torch.int64))

    @property
    def epsilon(self) -> float:
        return float(self.schedule(int(self.env_steps)))

    def step(self, frames: int = 1) -> None:
        self.env_steps += int(frames)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        eps = self.epsilon
        if exploration_type() in (ExplorationType.RANDOM, None) and eps > 0:
            action = tensordict.get(self.action_key)
            explore = torch.rand(action.shape, device=action.device) < eps
            random_action = torch.randint(self.num_actions, action.shape, device=action.device)
            tensordict.set(self.action_key, torch.where(explore, random_action, action))
        tensordict.set("epsilon", torch.full(tensordict.batch_size, eps, device=tensordict.device))
        return tensordict


class GaussianExploration(TensorDictModuleBase):
    """u_k = clip(h(x_k) + sigma_k (high - low) / 2 * N(0, I), low, high) (deck 000 slide 50).

    sigma_k is a fraction of the action half-range and follows an :class:`EpsilonSchedule`
    (constant, or decaying: linear, exponential, glie) over env steps; like :class:`EpsilonGreedy`
    it explores only under ``ExplorationType.RANDOM``, keeps its step count in a buffer
    (checkpointed), and :meth:`step` advances it. Each action dimension gets its own noise.
    With ``random_prob`` p > 0 a copy's whole action is instead uniform in [low, high] with
    probability p (the HER baselines' ``random_eps``).
    """

    def __init__(
        self,
        action_low,
        action_high,
        schedule: EpsilonSchedule,
        action_key: str = "action",
        random_prob: float = 0.0,
    ):
        super().__init__()
        low = torch.as_tensor(action_low, dtype=torch.float32).reshape(-1)
        high = torch.as_tensor(action_high, dtype=torch.float32).reshape(-1)
        if low.shape != high.shape or not (high > low).all():
            raise ConfigError(f"action bounds need low < high, got low={low.tolist()} high={high.tolist()}")
        if not 0.0 <= float(random_prob) <= 1.0:
            raise ConfigError(f"algo.exploration.random_prob must be in [0, 1], got {random_prob}")
        self.schedule = schedule
        self.action_key = action_key
        self.random_prob = float(random_prob)
        self.in_keys = [action_key]
        self.out_keys = [action_key]
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.register_buffer("env_steps", torch.zeros((), dtype=torch.int64))

    @property
    def sigma(self) -> float:
        return float(self.schedule(int(self.env_steps)))

    def step(self, frames: int = 1) -> None:
        self.env_steps += int(frames)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        sigma = self.sigma
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        action = tensordict.get(self.action_key)
        low, high = self.low.to(action), self.high.to(action)
        if sigma > 0:
            noise = torch.randn_like(action) * (sigma * 0.5 * (high - low))
            action = torch.clamp(action + noise, low, high)
        if self.random_prob > 0:
            uniform = low + (high - low) * torch.rand_like(action)
            pick = torch.rand(action.shape[:-1] + (1,), device=action.device) < self.random_prob
            action = torch.where(pick, uniform, action)
        tensordict.set(self.action_key, action)
        return tensordict
