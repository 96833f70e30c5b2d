"""Batched deterministic evaluation: N greedy episodes at once on an N-copy env.

Goal-conditioned envs (Fetch) also give each episode's success: ``is_success`` at its last step
(Plappert et al. 2018's success rate).

The evaluation env is reseeded before every evaluation, so each one starts from the same N
initial states and successive evaluations differ only through the policy. An episode's return is
the sum of rewards up to and including its first ``done``; copies that finish early keep
stepping (auto-reset) but their later rewards are masked out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type


@dataclass
class EvalResult:
    returns: torch.Tensor  # [N] undiscounted return of each episode
    lengths: torch.Tensor  # [N] steps until the first done (max_steps if none)
    wall_time_s: float
    observations: torch.Tensor | None = field(default=None, repr=False)  # [N, T, d] when kept
    actions: torch.Tensor | None = field(default=None, repr=False)  # [N, T, ...] when kept
    states: torch.Tensor | None = field(
        default=None, repr=False
    )  # [N, T, s] physical states, where the env has them
    successes: torch.Tensor | None = None  # [N] goal envs: ``is_success`` at the episode's last step

    KEYS = ("return_mean", "return_std", "episodes", "success_rate")

    @property
    def return_mean(self) -> float:
        return float(self.returns.mean())

    @property
    def return_std(self) -> float:
        return float(self.returns.std(unbiased=False))

    @property
    def episodes(self) -> int:
        return int(self.returns.numel())

    @property
    def success_rate(self) -> float | None:
        """The share of successful episodes, exact (count / episodes: 19 / 20 is 0.95, where a
        float32 mean gives 0.9499999881 and would miss a ``train.stop_success_rate`` of 0.95)."""
        return None if self.successes is None else int(self.successes.sum()) / self.successes.numel()

    def as_dict(self) -> dict:
        out = {"return_mean": self.return_mean, "return_std": self.return_std, "episodes": self.episodes}
        if self.successes is not None:
            out["success_rate"] = self.success_rate
        return out


@torch.no_grad()
def evaluate(
    env: EnvBase, policy, *, max_steps: int, seed: int | None = None, keep_observations: bool = False
) -> EvalResult:
    """Runs ``env.batch_size[0]`` greedy episodes of at most ``max_steps`` steps in parallel."""
    start = time.perf_counter()
    if seed is not None:
        env.set_seed(int(seed))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(
            max_steps,
            policy,
            break_when_any_done=False,
            break_when_all_done=True,
            trust_policy=isinstance(policy, TensorDictModuleBase),
        )
    reward = rollout.get(("next", "reward")).reshape(*rollout.batch_size, -1).sum(-1)
    done = rollout.get(("next", "done")).reshape(*rollout.batch_size, -1).any(-1)
    if reward.ndim == 1:
        reward, done = reward.unsqueeze(0), done.unsqueeze(0)
    finished_before = torch.cumsum(done.long(), -1) - done.long()
    alive = finished_before == 0
    returns = (reward * alive).sum(-1)
    lengths = alive.sum(-1)
    observations = rollout.get("observation") if keep_observations else None
    actions = rollout.get("action") if keep_observations else None
    states = rollout.get("state", None) if keep_observations else None
    successes = None
    success = rollout.get(("next", "is_success"), None)
    if success is not None:
        success = success.reshape(done.shape)
        last = (lengths - 1).clamp(min=0, max=success.shape[-1] - 1)
        successes = success.gather(-1, last.unsqueeze(-1)).squeeze(-1).bool()
    return EvalResult(
        returns.float(),
        lengths,
        time.perf_counter() - start,
        observations,
        successes=successes,
        actions=actions,
        states=states,
    )
