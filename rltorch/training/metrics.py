"""What a run counts and averages: its counters, the episodes finished by the collector, the window
of update statistics between two scalar logs, and the divergence guard.

Episode returns are summed here, batched over copies, rather than by TorchRL's ``RewardSum`` /
``StepCounter`` transforms: those would add keys to the env's specs and to the collector's carrier
(so to every checkpoint's collection state), where a sum over the batch's time axis is enough.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase


def seconds_since_process_start() -> float | None:
    """Wall seconds since this process started: Linux's start time in clock ticks since boot
    against ``CLOCK_BOOTTIME``; else psutil's create time if it is installed; else None."""
    try:
        with open("/proc/self/stat") as stat:
            ticks = int(stat.read().rsplit(")", 1)[1].split()[19])
        return time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        try:
            import psutil
        except ImportError:
            return None
        return time.time() - psutil.Process().create_time()


@dataclass
class Counters:
    env_steps: int = 0
    updates: int = 0
    episodes: int = 0
    update_credit: float = 0.0
    wall_time_s: float = 0.0  # over all segments of the run (a resumed run adds up)
    eval_wall_time_s: float = 0.0
    segments: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    def step(self, unit: str) -> int:
        """The x-axis of logs, evaluations and checkpoints: ``env_steps``, or a planner's ``updates`` (sweeps)."""
        return getattr(self, unit)


class EpisodeTracker:
    """Returns and lengths of the episodes in progress in every copy; logs those that end."""

    def __init__(self, shape: torch.Size):
        self.episode_return = torch.zeros(shape)
        self.episode_length = torch.zeros(shape, dtype=torch.long)

    def record(self, batch: TensorDictBase, logger, env_steps: int) -> list[float]:
        """Adds a collector batch [copies, T]; logs ``train/episode_return`` / ``_length`` (and
        ``train/success_rate`` on goal envs) of the episodes it ends; returns their returns."""
        reward = batch.get(("next", "reward")).reshape(*batch.batch_size, -1).sum(-1).float().cpu()
        done = batch.get(("next", "done")).reshape(*batch.batch_size, -1).any(-1).cpu()
        success = batch.get(("next", "is_success"), None)
        if reward.ndim == 1:
            reward, done = reward.unsqueeze(0), done.unsqueeze(0)
        if success is not None:
            success = success.reshape(done.shape).cpu()
            if done.any():
                logger.scalars({"train/success_rate": int(success[done].sum()) / int(done.sum())}, env_steps)
        finished = []
        for t in range(reward.shape[-1]):
            self.episode_return += reward[..., t]
            self.episode_length += 1
            ended = done[..., t]
            if ended.any():
                finished += self.episode_return[ended].tolist()
                logger.scalars(
                    {"train/episode_length": float(self.episode_length[ended].float().mean())}, env_steps
                )
                self.episode_return[ended] = 0.0
                self.episode_length[ended] = 0
        for value in finished:
            logger.scalars({"train/episode_return": value}, env_steps)
        return finished

    def state_dict(self) -> dict:
        return {"episode_return": self.episode_return.clone(), "episode_length": self.episode_length.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.episode_return = state["episode_return"].clone()
        self.episode_length = state["episode_length"].clone()


class UpdateWindow:
    """Sums of each update statistic since the last scalar log, and their counts."""

    def __init__(self):
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, int] = {}

    def add(self, sums: dict[str, torch.Tensor], count: int) -> None:
        for key, value in sums.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + count

    def means(self) -> dict[str, float]:
        """The window's means under their tags (``losses/``, ``diagnostics/``, ``values/``); empties it."""
        values = {}
        for key, value in self.sums.items():
            mean = float(value) / self.counts[key]
            if key.startswith("loss_"):
                values[f"losses/{key}"] = mean
            elif key.startswith("grad_norm"):
                values[f"diagnostics/{key}"] = mean
            else:
                values[f"values/{key}"] = mean
        self.sums, self.counts = {}, {}
        return values

    def state_dict(self) -> dict:
        return {
            "window": {key: torch.as_tensor(value) for key, value in self.sums.items()},
            "window_counts": dict(self.counts),
        }

    def load_state_dict(self, state: dict) -> None:
        self.sums = dict(state["window"])
        self.counts = dict(state["window_counts"])


def non_finite(sums: dict[str, torch.Tensor], parameters: list[torch.Tensor]) -> list[str]:
    """The loss terms that are not finite, else ``["parameters"]`` when a parameter is not (one sum
    over all parameters per batch), else nothing: the divergence guard."""
    bad = [key for key, value in sums.items() if key.startswith("loss_") and not torch.isfinite(value)]
    if (
        not bad
        and parameters
        and not torch.isfinite(torch.cat([p.detach().reshape(-1) for p in parameters]).sum())
    ):
        bad = ["parameters"]
    return bad
