"""Batched deterministic evaluation: N greedy episodes at once on an N-copy env.

Envs with an ``is_success`` signal (Fetch's goals, the DC-motor pendulum's target set) also give
each episode's success, by one of two rules (``eval.success``):

- ``last``: ``is_success`` at the episode's last step (Plappert et al. 2018's success rate);
- ``held``: ``is_success`` at every step from ``success_from`` (the state after that many steps)
  to the episode's last one: the set reached by then and never left (the DC-motor swing-up's
  judge, :func:`rltorch.planning.fuzzy.dc_motor_swing_up`: inside by 3 s, kept to 5 s, is
  ``held`` from step 600 of a 1000-step episode). An episode that ends before ``success_from``
  counts its last state only.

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

from rltorch.errors import ConfigError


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
    successes: torch.Tensor | None = None  # [N] envs with ``is_success``: the episode's success (rule above)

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


SUCCESS_RULES = ("last", "held")


def episode_success(success: torch.Tensor, lengths: torch.Tensor, rule: str = "last", start: int = 0):
    """Each episode's success from its per-step ``is_success`` [N, T] (entry t: the state after
    t + 1 steps) and its length [N]: ``last`` the entry at its last step, ``held`` every entry from
    step ``start`` (the state after ``start`` steps; 0 and 1 both mean from the first step) to its
    last (its last alone where it ended before ``start``)."""
    if rule not in SUCCESS_RULES:
        raise ConfigError(f"eval.success={rule!r} is not one of {list(SUCCESS_RULES)}")
    if isinstance(start, bool) or int(start) != start or start < 0:
        raise ConfigError(f"eval.success_from must be an integer >= 0, got {start!r}")
    success = success.bool()
    last = (lengths - 1).clamp(min=0, max=success.shape[-1] - 1)
    at_last = success.gather(-1, last.unsqueeze(-1)).squeeze(-1)
    if rule == "last":
        return at_last
    steps = torch.arange(success.shape[-1], device=success.device)
    first = last.clamp(max=max(int(start) - 1, 0))
    window = (steps >= first.unsqueeze(-1)) & (steps <= last.unsqueeze(-1))
    return (success | ~window).all(-1)


def eval_options(cfg_eval, info) -> dict:
    """The keyword arguments of :func:`evaluate` that ``eval`` sets: the episode length
    (``eval.max_steps``, else the env's) and the success rule (``eval.success``, ``eval.success_from``)."""
    max_steps = cfg_eval.get("max_steps")
    return {
        "max_steps": int(info.max_steps if max_steps is None else max_steps),
        "success_rule": str(cfg_eval.get("success", "last")),
        "success_from": int(cfg_eval.get("success_from", 0)),
    }


@torch.no_grad()
def evaluate(
    env: EnvBase,
    policy,
    *,
    max_steps: int,
    seed: int | None = None,
    keep_observations: bool = False,
    success_rule: str = "last",
    success_from: int = 0,
) -> EvalResult:
    """Runs ``env.batch_size[0]`` greedy episodes of at most ``max_steps`` steps in parallel; an
    env with ``is_success`` also gives each episode's success by ``success_rule`` (``last`` |
    ``held`` from step ``success_from``, see :func:`episode_success`)."""
    if success_rule == "held" and success_from > max_steps:
        raise ConfigError(
            f"eval.success_from={success_from} lies past the end of the {max_steps}-step evaluation "
            "episodes: at most eval.max_steps (or the env's episode length)"
        )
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
        successes = episode_success(success.reshape(done.shape), lengths, success_rule, success_from)
    return EvalResult(
        returns.float(),
        lengths,
        time.perf_counter() - start,
        observations,
        successes=successes,
        actions=actions,
        states=states,
    )
