"""Exploration schedules and epsilon-greedy action choice (deck 000 slide 27, deck 001 GLIE).

eps_k for step k:
- ``constant``:    eps_k = start;
- ``linear``:      start -> end over ``steps`` steps, then end;
- ``exponential``: eps_k = max(end, start * (end / start)^(k / steps));
- ``glie``:        eps_k = start / (1 + k / steps), greedy in the limit with infinite exploration
                   (Singh et al. 2000), which SARSA needs to converge (deck 001).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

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
