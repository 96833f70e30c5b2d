"""Exploration schedules and epsilon-greedy action choice (deck 000 slide 27, deck 001 GLIE).

eps_k for step k:
- ``constant``:    eps_k = start;
- ``linear``:      start -> end over ``steps`` steps, then end;
- ``exponential``: eps_k = max(end, start * (end / start)^(k / steps));
- ``glie``:        eps_k = start / (1 + k / steps), greedy in the limit with infinite exploration
                   (Singh et al. 2000), which SARSA needs to converge (deck 001).

As TorchRL policy modules: :class:`EpsilonGreedy` (with probability eps_k a uniform action among
the M discrete ones, otherwise the greedy argmax_u Q(x, u) that ``QValueModule`` wrote) and
:class:`GaussianExploration` (slide 50). k lives in a buffer, so it is part of ``state_dict()`` and
a resumed run continues the same schedule; both explore only under TorchRL's
``ExplorationType.RANDOM`` (what collectors use).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from rltorch.choices import SCHEDULES
from rltorch.errors import ConfigError, check_choice, check_positive, check_probability


@dataclass(frozen=True)
class EpsilonSchedule:
    schedule: str = "constant"
    start: float = 0.1
    end: float = 0.05
    steps: int = 10_000
    name: str = "exploration"  # the config key named in error messages

    def __post_init__(self):
        check_choice(self.schedule, f"{self.name}.schedule", SCHEDULES)
        check_probability(self.start, f"{self.name}.start")
        check_probability(self.end, f"{self.name}.end")
        check_positive(self.steps, f"{self.name}.steps")
        if self.schedule == "exponential" and (self.start <= 0 or self.end <= 0):
            raise ConfigError(f"{self.name}.start and {self.name}.end must be > 0 for schedule='exponential'")

    def __call__(self, step: int) -> float:
        k = max(int(step), 0)
        if self.schedule == "constant":
            return self.start
        if self.schedule == "linear":
            frac = min(k / self.steps, 1.0)
            return self.start + frac * (self.end - self.start)
        if self.schedule == "exponential":
            return max(self.end, self.start * (self.end / self.start) ** (k / self.steps))
        return self.start / (1.0 + k / self.steps)


def greedy_action(q: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """argmax_u Q(x, u), ties broken uniformly at random (a zero-initialised table has many)."""
    best = q >= q.max(-1, keepdim=True).values
    flat = best.reshape(-1, q.shape[-1]).float()
    return torch.multinomial(flat, 1, generator=generator).reshape(q.shape[:-1])


def epsilon_greedy(q: torch.Tensor, epsilon: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """u = argmax Q with probability 1 - eps, a uniformly random action with probability eps."""
    greedy = greedy_action(q, generator)
    shape = q.shape[:-1]
    random = torch.randint(q.shape[-1], shape, generator=generator)
    explore = torch.rand(shape, generator=generator) < epsilon
    return torch.where(explore, random, greedy)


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
