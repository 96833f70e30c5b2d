"""The cleaning robot of deck 000 (slides 9-12).

States X = {0, ..., 5}, actions U = {-1, +1} (indices 0 and 1), x' = x + u except in the
terminal states 0 and 5, reward +1 for picking up the power pack (x = 1, u = -1) and +5 for the
trash (x = 4, u = +1), 0 otherwise. Trials start in ``start_states`` (deck 000 slide 28: 2 or 3).
"""

from __future__ import annotations

import torch

from rltorch.envs.finite import FiniteMDPEnv
from rltorch.errors import ConfigError
from rltorch.mdp import FiniteMDP

ACTIONS = torch.tensor([-1, 1])


def cleaning_robot_mdp(start_states=(1, 2, 3, 4), power_pack: float = 1.0, trash: float = 5.0) -> FiniteMDP:
    states = torch.arange(6)
    terminal = (states == 0) | (states == 5)
    starts = torch.as_tensor(start_states, dtype=torch.long).reshape(-1)
    if (
        starts.numel() == 0
        or bool(terminal[starts.clamp(0, 5)].any())
        or int(starts.min()) < 0
        or int(starts.max()) > 5
    ):
        raise ConfigError(f"start_states must be nonterminal states in 1..4, got {list(start_states)}")
    next_state = torch.where(terminal.unsqueeze(-1), states.unsqueeze(-1), states.unsqueeze(-1) + ACTIONS)
    reward = torch.zeros(6, 2)
    reward[1, 0] = power_pack
    reward[4, 1] = trash
    return FiniteMDP.deterministic(
        next_state,
        reward,
        terminal,
        start_states=starts,
        state_names=tuple(str(s) for s in range(6)),
        action_names=("-1", "+1"),
    )


class CleaningRobotEnv(FiniteMDPEnv):
    """Batched cleaning robot; ``observation`` is the cell x as a float [1]."""

    def __init__(self, batch_size=(), start_states=(2, 3), seed=None, max_steps=None):
        super().__init__(
            cleaning_robot_mdp(start_states), batch_size=batch_size, seed=seed, max_steps=max_steps
        )
