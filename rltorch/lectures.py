"""The lectures' experiments as functions returning numbers (used by tests and the reproduce script).

Deck 000: the cleaning robot with Q-iteration, Q-learning and SARSA. Deck 001: the averaging-bias
example, the divergence example, and the 51 x 51 maze with a two-tiling CMAC (one tiling on x,
one on y) for standard and averaging sample-based DP.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rltorch.approximators.features import Normalized, OneHot, TileCoding
from rltorch.envs.cleaning_robot import CleaningRobotEnv, cleaning_robot_mdp
from rltorch.envs.divergence import STATE_VALUES, divergence_mdp, divergence_threshold
from rltorch.envs.maze import maze_mdp, maze_tile_bounds
from rltorch.exploration import EpsilonSchedule
from rltorch.learning.online import OnlineResult, learn_online, online_value_iteration
from rltorch.mdp import FiniteMDP
from rltorch.planning.dp import PlanningResult, greedy_steps_to_goal, q_iteration, sample_based_q_iteration

UPDATES = ("standard", "averaging")


def cleaning_robot_optimum(gamma: float = 0.5) -> PlanningResult:
    """Q* and h* of the cleaning robot by Q-iteration (deck 000 slides 19 and 23)."""
    return q_iteration(cleaning_robot_mdp(), gamma)


def cleaning_robot_learning(
    target: str = "q_learning",
    *,
    num_steps: int = 3000,
    learners: int = 32,
    alpha: float = 0.2,
    epsilon: float = 0.3,
    gamma: float = 0.5,
    seed: int = 0,
) -> OnlineResult:
    """Deck 000 slide 28: alpha = 0.2, constant epsilon = 0.3, x_0 = 2 or 3 at random."""
    env = CleaningRobotEnv(batch_size=learners, start_states=(2, 3))
    return learn_online(
        env,
        OneHot(6),
        gamma=gamma,
        alpha=alpha,
        num_steps=num_steps,
        target=target,
        exploration=EpsilonSchedule("constant", epsilon),
        seed=seed,
    )


def epsilon_greedy_fixed_point(
    mdp: FiniteMDP, gamma: float, epsilon: float, iterations: int = 2000
) -> torch.Tensor:
    """Q of the epsilon-greedy policy w.r.t. itself, the point SARSA with constant epsilon tends to.

    Q(x, u) = rho(x, u) + gamma [(1 - eps) max_u' Q(x', u') + eps mean_u' Q(x', u')].
    """
    q = torch.zeros(mdp.num_states, mdp.num_actions)
    for _ in range(iterations):
        q_next = q[mdp.next_state.squeeze(-1)]
        value = (1 - epsilon) * q_next.max(-1).values + epsilon * q_next.mean(-1)
        live = (~mdp.terminal[mdp.next_state.squeeze(-1)]).float()
        q = (mdp.expected_reward() + gamma * live * value).masked_fill(mdp.terminal.unsqueeze(-1), 0.0)
    return q


def averaging_bias_example() -> dict[str, float]:
    """Deck 001: examples phi = 0.5 -> 1 and phi = 1 -> 2; standard DP gives 2, averaging 5/3.

    Built as a model with two sample states, one action each leading to a terminal state with
    reward 1 and 2, and one feature phi = (0.5, 1); solved by :func:`sample_based_q_iteration`.
    """
    mdp = FiniteMDP.deterministic(
        torch.tensor([[2], [2], [2]]), torch.tensor([[1.0], [2.0], [0.0]]), torch.tensor([False, False, True])
    )
    features = torch.tensor([[0.5], [1.0], [0.0]])
    return {
        update: float(sample_based_q_iteration(mdp, features, 0.0, update=update).theta.squeeze())
        for update in UPDATES
    }


@dataclass
class DivergenceRow:
    gamma: float
    h: float
    threshold: float
    update: str
    diverged_fraction: float
    max_abs_theta: float


def divergence_experiment(
    gammas=(0.6, 0.8, 0.9, 1.0),
    hs=(2.5, 10.0),
    *,
    runs: int = 64,
    num_steps: int = 4000,
    alpha: float = 0.2,
    seed: int = 0,
) -> list[DivergenceRow]:
    """Online value iteration on deck 001's example; the agent leaves s = 0.5 with probability 1/h.

    h is the mean number of visits to s = 0.5 per trial (uniform exploration over the ten
    actions gives h = 10). Standard updates must diverge exactly when h > 1 / (0.5 gamma - 0.25).
    """
    mdp = divergence_mdp()
    features = STATE_VALUES.unsqueeze(-1)
    rows = []
    for gamma in gammas:
        for h in hs:
            behaviour = torch.full((10,), (1 - 1 / h) / 9)
            behaviour[-1] = 1 / h
            for update in UPDATES:
                result = online_value_iteration(
                    mdp,
                    features,
                    gamma=gamma,
                    alpha=alpha,
                    num_steps=num_steps,
                    update=update,
                    behaviour=behaviour,
                    runs=runs,
                    seed=seed,
                )
                rows.append(
                    DivergenceRow(
                        gamma,
                        h,
                        divergence_threshold(gamma),
                        update,
                        float(result.diverged.float().mean()),
                        float(result.max_abs_theta.median()),
                    )
                )
    return rows


@dataclass
class MazeProblem:
    mdp: FiniteMDP
    cells: torch.Tensor
    features: torch.Tensor
    groups: list[torch.Tensor]

    def plan(self, gamma, update: str, **kwargs) -> PlanningResult:
        """Sample-based DP on this maze with its CMAC, one tiling per in-place group."""
        return sample_based_q_iteration(
            self.mdp, self.features, gamma, update=update, groups=self.groups, **kwargs
        )


def maze_problem(layout="empty", size: int = 51) -> MazeProblem:
    """The maze and deck 001's CMAC: one tiling on x, one on y, normalized (phi_bar = 1/2 each)."""
    mdp, cells = maze_mdp(layout, size)
    low, high = maze_tile_bounds(size)
    cmac = Normalized(TileCoding(low, high, size, [[0], [1]]))
    return MazeProblem(mdp, cells, cmac(cells.float()), cmac.groups)


def value_error(
    problem: MazeProblem, q: torch.Tensor, v_star: torch.Tensor, metric: str = "mae"
) -> torch.Tensor:
    """Error of V = max_u Q against V* over the non-goal states: mean |V - V*| or mean (V - V*)^2."""
    diff = (q.max(-1).values - v_star)[..., problem.mdp.nonterminal]
    return diff.abs().mean(-1) if metric == "mae" else diff.pow(2).mean(-1)


def maze_discount_sweep(
    gammas: torch.Tensor,
    *,
    layout="empty",
    sweep: str = "in_place",
    max_iterations: int = 20_000,
    tol: float = 1e-6,
) -> dict[str, dict[str, torch.Tensor]]:
    """Value-function error against the discount for standard and averaging DP (deck 001 figure)."""
    problem = maze_problem(layout)
    exact = q_iteration(problem.mdp, gammas, max_iterations=10_000)
    out = {}
    for update in UPDATES:
        result = problem.plan(gammas, update, sweep=sweep, max_iterations=max_iterations, tol=tol)
        out[update] = {
            "mae": value_error(problem, result.q, exact.values, "mae"),
            "mse": value_error(problem, result.q, exact.values, "mse"),
            "iterations": result.iterations,
            "converged": result.converged,
            "diverged": result.diverged,
        }
    return out


def maze_convergence(
    gamma: float,
    *,
    iterations: int = 16_000,
    record_every: int = 100,
    layout="empty",
    sweep: str = "in_place",
) -> dict[str, tuple[list[int], torch.Tensor]]:
    """Value-function error against the number of iterations (deck 001, "Convergence in the Empty Maze")."""
    problem = maze_problem(layout)
    v_star = q_iteration(problem.mdp, gamma, max_iterations=10_000).values
    out = {}
    for update in UPDATES:
        result = problem.plan(
            gamma,
            update,
            sweep=sweep,
            max_iterations=iterations,
            tol=0.0,
            record_every=record_every,
            callback=lambda theta: value_error(problem, problem.features @ theta, v_star),
        )
        history = torch.stack(result.history)
        recorded = list(range(record_every, iterations + 1, record_every))
        padded = torch.cat(
            [history[: len(recorded)], history[-1:].expand(max(len(recorded) - len(history), 0))]
        )
        out[update] = (recorded, padded)
    return out


def maze_init_sensitivity(
    gamma: float,
    scales=(100.0, 1000.0, 10000.0),
    *,
    draws: int = 10,
    max_iterations: int = 5000,
    sweep: str = "in_place",
    seed: int = 0,
    layout="empty",
) -> list[dict]:
    """Standard and averaging DP from theta_0 ~ U[0, scale] (deck 001, "Discussion empty maze (2)")."""
    problem = maze_problem(layout)
    v_star = q_iteration(problem.mdp, gamma, max_iterations=10_000).values
    generator = torch.Generator().manual_seed(seed)
    rows = []
    for scale in scales:
        theta0 = (
            torch.rand((draws,) + (problem.features.shape[1], problem.mdp.num_actions), generator=generator)
            * scale
        )
        for update in UPDATES:
            result = problem.plan(
                gamma, update, sweep=sweep, theta0=theta0, max_iterations=max_iterations, bound=1e8
            )
            values = result.values[:, problem.mdp.nonterminal]
            rows.append(
                {
                    "update": update,
                    "scale": scale,
                    "draws": draws,
                    "converged": int(result.converged.sum()),
                    "diverged": int(result.diverged.sum()),
                    "error_median": float(value_error(problem, result.q, v_star).median()),
                    "spread_between_draws": float((values - values[:1]).abs().max()),
                }
            )
    return rows


def wall_maze_steps(
    gammas: torch.Tensor, *, max_steps: int = 1000, max_iterations: int = 20_000
) -> dict[str, torch.Tensor]:
    """Total greedy steps to the goal from all starts in the wall maze (deck 001 figure)."""
    problem = maze_problem("wall")
    out = {"optimal": greedy_steps_to_goal(problem.mdp, q_iteration(problem.mdp, 1.0).q, max_steps).sum(-1)}
    for update in UPDATES:
        result = problem.plan(gammas, update, max_iterations=max_iterations)
        out[update] = greedy_steps_to_goal(problem.mdp, result.q, max_steps).sum(-1)
    return out
