"""A batch of transitions in TorchRL's layout, for the losses' tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict


def transition_batch(observation, action, reward, next_observation, terminated=None) -> TensorDict:
    """``(x, u, r, x', terminated)`` as a TensorDict: ``next`` holds x', r, terminated and done
    (= terminated: these transitions never truncate); ``terminated`` defaults to all False."""
    n = observation.shape[0]
    if terminated is None:
        terminated = torch.zeros(n, dtype=torch.bool)
    terminated = terminated.reshape(n, 1)
    return TensorDict(
        {
            "observation": observation,
            "action": action,
            "next": {
                "observation": next_observation,
                "reward": reward.reshape(n, 1),
                "terminated": terminated,
                "done": terminated.clone(),
            },
        },
        batch_size=[n],
    )
