"""Grid mazes of deck 001's experiments: 51 x 51, one goal, actions North/East/South/West.

Every step costs -1; moving into the border or a wall leaves the robot in place; the goal is
terminal (absorbing, value 0); every other free cell can be a start. States are the free cells,
numbered row by row; ``cells[s] = (x, y)``, the observation a CMAC reads. Layouts:

- ``empty``: no walls, goal in the top-right corner (50, 50);
- ``wall``: a vertical wall at x = 25 from y = 0 up to y = 40 (a gap of 10 cells at the top,
  y = 41..50), goal at (38, 25), the centre of the right side (x = 26..50) of the wall; 2559
  starts, 100,741 steps in total on shortest paths.

A custom layout is a list of equal-length strings: ``#`` wall, ``G`` the goal, ``.`` free; the
first string is the top row (largest y).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from rltorch.envs.finite import FiniteMDPEnv
from rltorch.errors import ConfigError
from rltorch.mdp import FiniteMDP

MOVES = torch.tensor([[0, 1], [1, 0], [0, -1], [-1, 0]])
ACTION_NAMES = ("N", "E", "S", "W")
LAYOUTS = ("empty", "wall")


def layout_grid(
    layout: str | Sequence[str] = "empty", size: int = 51
) -> tuple[torch.Tensor, tuple[int, int]]:
    """(free[x, y] bool grid, goal (x, y)) of a named or ASCII layout."""
    if isinstance(layout, str):
        if layout not in LAYOUTS:
            raise ConfigError(
                f"maze layout {layout!r} is unknown; allowed: {list(LAYOUTS)} or a list of strings"
            )
        if size < 5:
            raise ConfigError(f"maze size must be >= 5, got {size}")
        free = torch.ones(size, size, dtype=torch.bool)
        mid = size // 2
        if layout == "empty":
            return free, (size - 1, size - 1)
        free[mid, : size - size // 5] = False
        return free, (mid + (size - mid) // 2, mid)
    rows = list(layout)
    if not rows or len({len(r) for r in rows}) != 1 or any(set(r) - set("#G.") for r in rows):
        raise ConfigError("a custom maze layout must be equal-length strings of '#', 'G' and '.'")
    goals = [(x, len(rows) - 1 - y) for y, r in enumerate(rows) for x, c in enumerate(r) if c == "G"]
    if len(goals) != 1:
        raise ConfigError(f"a custom maze layout needs exactly one 'G', found {len(goals)}")
    free = torch.tensor(
        [[rows[len(rows) - 1 - y][x] != "#" for y in range(len(rows))] for x in range(len(rows[0]))]
    )
    return free, goals[0]


def maze_mdp(layout: str | Sequence[str] = "empty", size: int = 51) -> tuple[FiniteMDP, torch.Tensor]:
    """The maze as a deterministic FiniteMDP and its cells [S, 2] (x, y)."""
    free, goal = layout_grid(layout, size)
    width, height = free.shape
    cells = torch.nonzero(free.t()).flip(-1)
    index = torch.full((width, height), -1, dtype=torch.long)
    index[cells[:, 0], cells[:, 1]] = torch.arange(len(cells))
    target = cells.unsqueeze(1) + MOVES
    inside = (
        (target[..., 0] >= 0) & (target[..., 0] < width) & (target[..., 1] >= 0) & (target[..., 1] < height)
    )
    clipped = torch.stack([target[..., 0].clamp(0, width - 1), target[..., 1].clamp(0, height - 1)], -1)
    blocked = ~inside | ~free[clipped[..., 0], clipped[..., 1]]
    here = torch.arange(len(cells)).unsqueeze(-1).expand(-1, 4)
    next_state = torch.where(blocked, here, index[clipped[..., 0], clipped[..., 1]])
    terminal = (cells[:, 0] == goal[0]) & (cells[:, 1] == goal[1])
    reward = torch.full(next_state.shape, -1.0)
    mdp = FiniteMDP.deterministic(next_state, reward, terminal, action_names=ACTION_NAMES)
    return mdp, cells


def maze_tile_bounds(size: int = 51) -> tuple[list[float], list[float]]:
    """Bounds of the cell coordinates so that each integer x (or y) gets its own tile."""
    return [-0.5, -0.5], [size - 0.5, size - 0.5]


class MazeEnv(FiniteMDPEnv):
    """Batched grid maze; ``observation`` is (x, y) as floats."""

    def __init__(
        self,
        layout: str | Sequence[str] = "empty",
        size: int = 51,
        batch_size=(),
        max_steps: int | None = 1000,
        seed=None,
    ):
        mdp, cells = maze_mdp(layout, size)
        self.cells = cells
        super().__init__(
            mdp, observations=cells.float(), batch_size=batch_size, max_steps=max_steps, seed=seed
        )
