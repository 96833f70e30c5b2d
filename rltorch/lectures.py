"""The lectures' experiments as functions returning numbers (used by tests and the reproduce script).

Deck 000: the cleaning robot with Q-iteration, Q-learning and SARSA. Deck 001: the averaging-bias
example, the divergence example, and the 51 x 51 maze with a two-tiling CMAC (one tiling on x,
one on y) for standard and averaging sample-based DP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from rltorch.approximators.features import Normalized, OneHot, TileCoding
from rltorch.envs.cleaning_robot import CleaningRobotEnv, cleaning_robot_mdp
from rltorch.envs.divergence import STATE_VALUES, divergence_mdp, divergence_threshold
from rltorch.envs.maze import maze_mdp, maze_tile_bounds
from rltorch.exploration import EpsilonSchedule
from rltorch.learning.online import OnlineResult, OnlineVIResult, learn_online, online_value_iteration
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

    ``standard`` and ``averaging`` use the raw phi: averaging weights each target by phi,
    (0.5 * 1 + 1 * 2) / (0.5 + 1) = 5/3, which is the deck's number and its fixed-point check
    (1 - 5/3) 0.5 + (2 - 5/3) 1 = 0. With the deck's own normalised features phi_bar =
    phi / sum_j phi_j (= 1 here, one feature) both targets weigh the same and averaging gives
    their mean, 1.5 (``averaging_normalized``); the deck's example is therefore the averaging
    operator on unnormalised features, and so is what we compute for it.
    """
    mdp = FiniteMDP.deterministic(
        torch.tensor([[2], [2], [2]]), torch.tensor([[1.0], [2.0], [0.0]]), torch.tensor([False, False, True])
    )
    features = torch.tensor([[0.5], [1.0], [0.0]])
    out = {
        update: float(sample_based_q_iteration(mdp, features, 0.0, update=update).theta.squeeze())
        for update in UPDATES
    }
    normalized = features / features.sum(-1, keepdim=True).clamp_min(1e-30)
    out["averaging_normalized"] = float(
        sample_based_q_iteration(mdp, normalized, 0.0, update="averaging").theta.squeeze()
    )
    return out


def divergence_threshold_exact(gamma: float, alpha: float) -> float:
    """The h above which online standard updates with step size ``alpha`` diverge (deck 001's example).

    What :func:`divergence_experiment` iterates (``online_value_iteration``, V(s) = theta s,
    theta_0 = 1 > 0, terminal successors valued through the approximator): at s = 0.5 the target
    is gamma max(V(0.5), V(1)) = gamma theta, so theta <- theta + alpha (gamma theta - 0.5 theta) 0.5
    = (1 + alpha c) theta with c = 0.5 gamma - 0.25; at s = 1 the target is 0, so
    theta <- (1 - alpha) theta. A trial of K visits to s = 0.5 multiplies theta by
    (1 + alpha c)^K (1 - alpha); with E[K] = h, log theta drifts by
    h log(1 + alpha c) + log(1 - alpha) per trial (a random walk when K is random), so theta grows
    without bound (almost surely) exactly when

        h > h*(gamma, alpha) = -log(1 - alpha) / log(1 + alpha c),

    and decays to 0 when h < h*. The deck's h > 1 / c sums the increments to first order in alpha
    and is the limit alpha -> 0; for every alpha > 0, h* > 1 / c (0.2 and gamma = 0.9: 5.689, not 5).
    The mean E[theta] (not the typical run) already grows for h > 1 / c + alpha, carried by rare
    long stays at s = 0.5. Infinite (never diverges) for gamma <= 0.5.
    """
    slope = 0.5 * gamma - 0.25
    if slope <= 0:
        return float("inf")
    return -math.log1p(-alpha) / math.log1p(alpha * slope)


def divergence_growth_rate_exact(gamma: float, h: float, alpha: float) -> float:
    """E[log theta] gained per step by online standard updates: (h log(1 + alpha c) + log(1 - alpha)) / (h + 1).

    A trial is K visits to s = 0.5 and one to s = 1 (mean length h + 1 steps); its sign is the sign
    of h - :func:`divergence_threshold_exact`, for theta > 0.
    """
    slope = 0.5 * gamma - 0.25
    return (h * math.log1p(alpha * slope) + math.log1p(-alpha)) / (h + 1)


def _leaving_behaviour(h: float) -> torch.Tensor:
    """Action 1.0 (to the absorbing s = 1) with probability 1/h, the nine others uniformly."""
    behaviour = torch.full((10,), (1 - 1 / h) / 9)
    behaviour[-1] = 1 / h
    return behaviour


@dataclass
class DivergenceRow:
    gamma: float
    h: float
    threshold: float
    update: str
    diverged_fraction: float
    max_abs_theta: float
    exact_threshold: float = float("nan")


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
    actions gives h = 10). ``threshold`` is the deck's h > 1 / (0.5 gamma - 0.25), the
    small-step-size limit; ``exact_threshold`` is :func:`divergence_threshold_exact` for this
    ``alpha``: standard updates diverge (almost surely, given enough steps) exactly when h is
    above it, and decay to 0 below it. A run counts as diverged when |theta| passes 1e6 within
    ``num_steps``, so just above the threshold, where the growth is slow, the fraction is below 1.
    All (gamma, h) cells run as one batch of ``runs`` runs each, per update.
    """
    cells = [(float(gamma), float(h), float(alpha)) for gamma in gammas for h in hs]
    results = {
        update: _divergence_batch(cells, runs, num_steps, update=update, bound=1e6, seed=seed)
        for update in UPDATES
    }
    rows = []
    for index, (gamma, h, _) in enumerate(cells):
        for update in UPDATES:
            result = results[update]
            runs_of_cell = slice(index * runs, (index + 1) * runs)
            rows.append(
                DivergenceRow(
                    gamma,
                    h,
                    divergence_threshold(gamma),
                    update,
                    float(result.diverged[runs_of_cell].float().mean()),
                    float(result.max_abs_theta[runs_of_cell].median()),
                    divergence_threshold_exact(gamma, alpha),
                )
            )
    return rows


def _divergence_batch(cells, runs, num_steps, *, update, bound, seed) -> OnlineVIResult:
    """``runs`` runs of each (gamma, h, alpha) cell in one :func:`online_value_iteration` batch."""
    gamma, _, alpha = torch.tensor(cells).repeat_interleave(runs, dim=0).unbind(-1)
    behaviour = torch.stack([_leaving_behaviour(h) for _, h, _ in cells]).repeat_interleave(runs, dim=0)
    return online_value_iteration(
        divergence_mdp(),
        STATE_VALUES.unsqueeze(-1),
        gamma=gamma,
        alpha=alpha,
        num_steps=num_steps,
        update=update,
        behaviour=behaviour,
        runs=runs * len(cells),
        bound=bound,
        seed=seed,
    )


def divergence_growth_rate(
    gamma: float, h: float, *, alpha: float = 0.2, runs: int = 1024, num_steps: int = 2000, seed: int = 0
) -> dict[str, float]:
    """Measured mean log(theta_T / theta_0) / T of standard online value iteration, and the exact rate.

    The sign tells growth (> 0) from decay (< 0) long before |theta| reaches a divergence bound,
    which is what distinguishes h just above :func:`divergence_threshold_exact` from h just below.
    """
    return divergence_growth_rates([(gamma, h, alpha)], runs=runs, num_steps=num_steps, seed=seed)[0]


def divergence_growth_rates(
    cells, *, runs: int = 1024, num_steps: int = 2000, seed: int = 0
) -> list[dict[str, float]]:
    """:func:`divergence_growth_rate` for each (gamma, h, alpha) of ``cells``, all in one batch."""
    cells = [tuple(float(v) for v in cell) for cell in cells]
    result = _divergence_batch(cells, runs, num_steps, update="standard", bound=1e30, seed=seed)
    theta = result.theta.squeeze(-1).double().view(len(cells), runs)
    hit_bound = result.diverged.double().view(len(cells), runs)
    return [
        {
            "measured": float(theta[i].log().mean()) / num_steps,
            "exact": divergence_growth_rate_exact(gamma, h, alpha),
            "grew_fraction": float((theta[i] > 1.0).double().mean()),
            "hit_bound": float(hit_bound[i].mean()),
        }
        for i, (gamma, h, alpha) in enumerate(cells)
    ]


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


def centre_goal_layout(size: int = 51) -> list[str]:
    """An empty maze with the goal in the centre cell (size // 2, size // 2), as an ASCII layout."""
    rows = ["." * size for _ in range(size)]
    rows[size // 2] = "." * (size // 2) + "G" + "." * (size - size // 2 - 1)
    return rows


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
    dtype: torch.dtype | None = None,
) -> dict[str, dict[str, torch.Tensor]]:
    """Value-function error against the discount for standard and averaging DP (deck 001 figure).

    ``dtype`` is the planners' precision (default float32; the lecture tables use float64).
    """
    problem = maze_problem(layout)
    exact = q_iteration(problem.mdp, gammas, max_iterations=10_000, dtype=dtype)
    out = {}
    for update in UPDATES:
        result = problem.plan(
            gammas, update, sweep=sweep, max_iterations=max_iterations, tol=tol, dtype=dtype
        )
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
    dtype: torch.dtype | None = None,
) -> dict[str, tuple[list[int], torch.Tensor]]:
    """Value-function error against the number of iterations (deck 001, "Convergence in the Empty Maze").

    In float32 (the default ``dtype``) standard DP's error at gamma = 1 stops falling at float32's
    resolution of values in the hundreds; float64 shows the curve below it.
    """
    problem = maze_problem(layout)
    v_star = q_iteration(problem.mdp, gamma, max_iterations=10_000, dtype=dtype).values
    out = {}
    for update in UPDATES:
        result = problem.plan(
            gamma,
            update,
            sweep=sweep,
            max_iterations=iterations,
            tol=0.0,
            record_every=record_every,
            callback=lambda theta: value_error(problem, problem.features.to(theta.dtype) @ theta, v_star),
            dtype=dtype,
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
    bound: float = 1e8,
    record_every: int = 500,
    updates=UPDATES,
    dtype: torch.dtype | None = None,
) -> list[dict]:
    """Standard and averaging DP from theta_0 ~ U[0, scale] (deck 001, "Discussion empty maze (2)").

    Per scale and update: how many of the ``draws`` converged and diverged (|theta| > ``bound``)
    within ``max_iterations``, the first / median / last iteration of divergence (-1 when none
    diverged), and ``growth_rate``, the median over diverged draws of d log max|theta| / d iteration
    over the (up to) 5000 iterations before each crossed the bound (NaN when none diverged). The
    draws are made in float32 whatever ``dtype``, so both precisions start from the same points.
    At gamma = 1 standard DP's divergence from U[0, 10000] takes more than 20,000 iterations.
    """
    problem = maze_problem(layout)
    v_star = q_iteration(problem.mdp, gamma, max_iterations=10_000, dtype=dtype).values
    generator = torch.Generator().manual_seed(seed)
    rows = []
    for scale in scales:
        theta0 = (
            torch.rand((draws,) + (problem.features.shape[1], problem.mdp.num_actions), generator=generator)
            * scale
        )
        for update in updates:
            result = problem.plan(
                gamma,
                update,
                sweep=sweep,
                theta0=theta0,
                max_iterations=max_iterations,
                bound=bound,
                dtype=dtype,
                record_every=record_every,
                callback=lambda theta: theta.abs().amax((-2, -1)),
            )
            values = result.values[:, problem.mdp.nonterminal]
            at = result.diverged_at[result.diverged]
            rows.append(
                {
                    "update": update,
                    "scale": scale,
                    "draws": draws,
                    "converged": int(result.converged.sum()),
                    "diverged": int(result.diverged.sum()),
                    "error_median": float(value_error(problem, result.q, v_star).median()),
                    "spread_between_draws": float((values - values[:1]).abs().max()),
                    "diverged_at_first": int(at.min()) if len(at) else -1,
                    "diverged_at_median": int(at.median()) if len(at) else -1,
                    "diverged_at_last": int(at.max()) if len(at) else -1,
                    "growth_rate": _growth_before_divergence(result),
                }
            )
    return rows


def _growth_before_divergence(result: PlanningResult, window: int = 5000) -> float:
    """Median d log max|theta| / d iteration over the ``window`` iterations before divergence."""
    if not result.diverged.any():
        return float("nan")
    iterations = torch.tensor(result.history_iterations)
    history = torch.stack(result.history).double()  # [records, draws]
    rates = []
    for member in torch.nonzero(result.diverged).squeeze(-1).tolist():
        before = torch.nonzero(iterations < int(result.diverged_at[member])).squeeze(-1)
        if len(before) < 2:
            continue
        last = int(before[-1])
        first = int(before[iterations[before] >= iterations[last] - window][0])
        if first == last:
            continue
        gain = history[last, member].log() - history[first, member].log()
        rates.append(float(gain) / int(iterations[last] - iterations[first]))
    return float(torch.tensor(rates).median()) if rates else float("nan")


def wall_maze_steps(
    gammas: torch.Tensor,
    *,
    max_steps: int = 1000,
    max_iterations: int = 20_000,
    dtype: torch.dtype | None = None,
) -> dict[str, torch.Tensor]:
    """Total greedy steps to the goal from all starts in the wall maze (deck 001 figure).

    The goal is at (38, 25); the optimum (shortest paths from all 2559 starts) is 100,741 steps.
    Below gamma ~0.7 the greedy actions of the approximate Q often tie to within float32's
    resolution, so the totals there depend on ``dtype`` (the lecture table uses float64).
    """
    problem = maze_problem("wall")
    optimum = q_iteration(problem.mdp, 1.0, dtype=dtype).q
    out = {"optimal": greedy_steps_to_goal(problem.mdp, optimum, max_steps).sum(-1)}
    for update in UPDATES:
        result = problem.plan(gammas, update, max_iterations=max_iterations, dtype=dtype)
        out[update] = greedy_steps_to_goal(problem.mdp, result.q, max_steps).sum(-1)
    return out
