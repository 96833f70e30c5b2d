"""Deck 001's divergence example ("Example demonstrating divergence").

One state variable s in {0.5, 1} with phi(s) = s, actions a in {0.1, ..., 1.0}; from s = 0.5 the
action 1.0 moves to the absorbing s = 1, any other action stays; all rewards are 0, s_0 = 0.5.
State index 0 is s = 0.5, index 1 is s = 1 (terminal: the trial ends there).
"""

from __future__ import annotations

import torch

from rltorch.envs.finite import FiniteMDPEnv
from rltorch.mdp import FiniteMDP

ACTION_VALUES = torch.linspace(0.1, 1.0, 10)
STATE_VALUES = torch.tensor([0.5, 1.0])


def divergence_mdp() -> FiniteMDP:
    next_state = torch.zeros(2, 10, dtype=torch.long)
    next_state[0, -1] = 1
    next_state[1] = 1
    return FiniteMDP.deterministic(
        next_state,
        torch.zeros(2, 10),
        torch.tensor([False, True]),
        start_states=torch.tensor([0]),
        state_names=("0.5", "1"),
        action_names=tuple(f"{a:.1f}" for a in ACTION_VALUES.tolist()),
    )


def divergence_threshold(gamma: float) -> float:
    """Deck 001's threshold h > 1 / (0.5 gamma - 0.25) for standard online value iteration: the
    small-step-size limit alpha -> 0. For a step size alpha the exact threshold is higher,
    -log(1 - alpha) / log(1 + alpha (0.5 gamma - 0.25)) (:func:`rltorch.lectures.divergence_threshold_exact`)."""
    slope = 0.5 * gamma - 0.25
    return float("inf") if slope <= 0 else 1.0 / slope


class DivergenceEnv(FiniteMDPEnv):
    """Batched divergence example; ``observation`` is s itself (0.5 or 1)."""

    def __init__(self, batch_size=(), seed=None):
        super().__init__(
            divergence_mdp(), observations=STATE_VALUES.unsqueeze(-1), batch_size=batch_size, seed=seed
        )
