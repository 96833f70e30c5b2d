"""Epsilon-greedy exploration with a schedule over env steps (deck 000 slide 42).

With probability eps_k the action is drawn uniformly from the M discrete actions, otherwise it
is the greedy argmax_u Q(x, u) that ``QValueModule`` wrote. k counts env steps; its value lives
in a buffer, so it is part of ``state_dict()`` and a resumed run continues the same schedule.

Schedules (``start`` = eps_0, ``end`` = eps_inf, ``steps`` = S):

- ``constant``:    eps_k = eps_0
- ``linear``:      eps_k = eps_0 + min(k / S, 1) (eps_inf - eps_0)
- ``exponential``: eps_k = eps_inf + (eps_0 - eps_inf) exp(-k / S)
- ``glie``:        eps_k = max(eps_0 / (1 + k / S), eps_inf) (greedy in the limit with infinite exploration)
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from rltorch.errors import ConfigError, check_probability

SCHEDULES = ("constant", "linear", "exponential", "glie")


def epsilon_at(step: int, schedule: str, start: float, end: float, steps: int) -> float:
    """eps_k of the schedule at env step k = ``step`` (see the module doc)."""
    if schedule == "constant":
        return start
    if schedule == "linear":
        return start + min(step / steps, 1.0) * (end - start)
    if schedule == "exponential":
        return end + (start - end) * math.exp(-step / steps)
    if schedule == "glie":
        return max(start / (1.0 + step / steps), end)
    raise ConfigError(f"exploration.schedule={schedule!r} is not one of {list(SCHEDULES)}")


class EpsilonGreedy(TensorDictModuleBase):
    """Replaces ``action`` by a uniform index in 0..M-1 with probability eps_k.

    Explores only under TorchRL's ``ExplorationType.RANDOM`` (what collectors use), so the same
    policy acts greedily inside ``set_exploration_type(DETERMINISTIC)``. Call :meth:`step` with
    the number of env steps taken to advance the schedule. Writes the current eps to ``epsilon``.
    """

    def __init__(self, num_actions: int, *, schedule: str = "linear", start: float = 1.0,
                 end: float = 0.05, steps: int = 10_000, action_key: str = "action"):
        super().__init__()
        if schedule not in SCHEDULES:
            raise ConfigError(f"exploration.schedule={schedule!r} is not one of {list(SCHEDULES)}")
        if int(steps) < 1:
            raise ConfigError(f"exploration.steps must be >= 1, got {steps}")
        self.num_actions = int(num_actions)
        self.schedule = schedule
        self.start = check_probability(start, "exploration.start")
        self.end = check_probability(end, "exploration.end")
        self.steps = int(steps)
        self.action_key = action_key
        self.in_keys = [action_key]
        self.out_keys = [action_key, "epsilon"]
        self.register_buffer("env_steps", torch.zeros((), dtype=torch.int64))

    @property
    def epsilon(self) -> float:
        return epsilon_at(int(self.env_steps), self.schedule, self.start, self.end, self.steps)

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
