"""Reproduce both lectures' results: prints tables, writes CSV tables and PNG figures.

    python scripts/reproduce_lectures.py [--out results/lectures] [--quick] [--only SECTION,...]

Deck 000: the cleaning robot (Q-iteration, Q-learning, SARSA). Deck 001: the averaging-bias
example, the divergence example (and its exact threshold for the step size used), and the
51 x 51 maze experiments with a two-tiling CMAC, planned in float64. Sections: cleaning_robot,
averaging_bias, divergence, divergence_threshold, maze (error vs discount, convergence, wall
maze, maze.png), init_sensitivity (gamma 0.5, 0.9), init_sensitivity_gamma1, and, only when
named in --only, critical_scale (the initial scale where standard DP starts to diverge at
gamma = 1; about 5 minutes).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rltorch import lectures  # noqa: E402
from rltorch.envs import cleaning_robot_mdp  # noqa: E402

DTYPE = torch.float64  # the maze tables and figures: float32 ties and floors change them (README)
SECTIONS = (
    "cleaning_robot",
    "averaging_bias",
    "divergence",
    "divergence_threshold",
    "maze",
    "init_sensitivity",
    "init_sensitivity_gamma1",
)
OPT_IN = ("critical_scale",)


def write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)


def markdown(header: list[str], rows: list[list]) -> str:
    def fmt(value):
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def section(title: str, header: list[str], rows: list[list], out: Path, name: str) -> None:
    print(f"\n## {title}\n")
    print(markdown(header, rows))
    write_csv(out / f"{name}.csv", header, rows)


def cleaning_robot(out: Path, quick: bool) -> None:
    optimum = lectures.cleaning_robot_optimum(0.5)
    steps = 1500 if quick else 3000
    learned = {
        t: lectures.cleaning_robot_learning(t, num_steps=steps, learners=32) for t in ("q_learning", "sarsa")
    }
    q_eps = lectures.epsilon_greedy_fixed_point(cleaning_robot_mdp(), 0.5, 0.3)
    rows = []
    for x in range(6):
        for j, u in enumerate((-1, 1)):
            tables = {t: r.q_table(torch.arange(6)).mean(0) for t, r in learned.items()}
            rows.append(
                [
                    x,
                    u,
                    float(optimum.q[x, j]),
                    float(tables["q_learning"][x, j]),
                    float(tables["sarsa"][x, j]),
                    float(q_eps[x, j]),
                ]
            )
    section(
        "Cleaning robot, gamma = 0.5 (deck 000 slides 19-28): Q* and learned Q (mean of 32 learners, "
        f"{steps} steps, alpha 0.2, eps 0.3)",
        ["x", "u", "Q* (Q-iteration)", "Q-learning", "SARSA", "Q of eps-greedy (SARSA's target)"],
        rows,
        out,
        "cleaning_robot_q",
    )
    policies = [
        [name, " ".join(f"{-1 if a == 0 else 1:+d}" for a in policy.tolist())]
        for name, policy in [("Q-iteration", optimum.policy[1:5])]
        + [(t, r.q_table(torch.arange(6)).mean(0).argmax(-1)[1:5]) for t, r in learned.items()]
    ]
    section(
        "Greedy policy h(1..4)", ["method", "h(1) h(2) h(3) h(4)"], policies, out, "cleaning_robot_policy"
    )


def averaging_bias(out: Path) -> None:
    values = lectures.averaging_bias_example()
    section(
        "Averaging bias (deck 001): examples phi=0.5 -> 1, phi=1 -> 2",
        ["update", "theta", "deck"],
        [
            ["standard", values["standard"], "2"],
            ["averaging (raw phi as weights, as the deck)", values["averaging"], "5/3"],
            ["averaging with phi_bar = phi / sum phi = 1", values["averaging_normalized"], "-"],
        ],
        out,
        "averaging_bias",
    )


def divergence(out: Path, quick: bool) -> None:
    rows = lectures.divergence_experiment(
        gammas=(0.6, 0.7, 0.8, 0.9, 1.0),
        hs=(2.5, 5.0, 10.0),
        runs=16 if quick else 64,
        num_steps=3000 if quick else 6000,
    )
    section(
        "Divergence example (deck 001): online value iteration, alpha 0.2; the deck's limit "
        "1/(0.5 gamma - 0.25) and the exact threshold -log(1 - alpha) / log(1 + alpha (0.5 gamma - 0.25))",
        [
            "gamma",
            "h",
            "deck's limit",
            "exact threshold",
            "must diverge (exact)",
            "update",
            "diverged fraction",
            "median max|theta|",
        ],
        [
            [
                r.gamma,
                r.h,
                r.threshold,
                r.exact_threshold,
                r.h > r.exact_threshold,
                r.update,
                r.diverged_fraction,
                r.max_abs_theta,
            ]
            for r in rows
        ],
        out,
        "divergence",
    )


def divergence_threshold(out: Path, quick: bool) -> None:
    runs, steps = (256, 2000) if quick else (1024, 2000)
    rows = []
    for gamma, alpha in ((0.9, 0.2), (1.0, 0.2), (0.8, 0.2), (0.9, 0.05), (0.9, 0.5), (0.7, 0.5)):
        limit = lectures.divergence_threshold(gamma)
        exact = lectures.divergence_threshold_exact(gamma, alpha)
        rate = {
            name: lectures.divergence_growth_rate(gamma, h, alpha=alpha, runs=runs, num_steps=steps)
            for name, h in (("limit", limit), ("below", 0.98 * exact), ("above", 1.02 * exact))
        }
        low, high = rate["below"]["measured"], rate["above"]["measured"]
        crossing = 0.98 * exact + 0.04 * exact * (-low) / (high - low)
        rows.append(
            [
                gamma,
                alpha,
                limit,
                limit + alpha,
                exact,
                crossing,
                rate["limit"]["measured"],
                rate["below"]["measured"],
                rate["below"]["exact"],
                rate["above"]["measured"],
                rate["above"]["exact"],
            ]
        )
    section(
        "Divergence threshold vs step size: mean log(theta_T) / T of standard online value iteration "
        f"({runs} runs x {steps} steps, theta_0 = 1) at the deck's limit and 2 % either side of the exact h*",
        [
            "gamma",
            "alpha",
            "deck's limit 1/c",
            "E[theta] grows above 1/c + alpha",
            "exact h*",
            "measured h* (zero crossing)",
            "rate at 1/c",
            "rate at 0.98 h*",
            "exact",
            "rate at 1.02 h*",
            "exact",
        ],
        rows,
        out,
        "divergence_threshold",
    )


def maze(out: Path, quick: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gammas = torch.linspace(0, 1, 21, dtype=DTYPE)
    started = time.perf_counter()
    sweep = lectures.maze_discount_sweep(gammas, dtype=DTYPE)
    elapsed = time.perf_counter() - started
    rows = [
        [
            float(g),
            float(sweep["standard"]["mae"][i]),
            float(sweep["averaging"]["mae"][i]),
            float(sweep["standard"]["mse"][i]),
            float(sweep["averaging"]["mse"][i]),
            int(sweep["standard"]["iterations"][i]),
            int(sweep["averaging"]["iterations"][i]),
            bool(sweep["standard"]["diverged"][i]),
        ]
        for i, g in enumerate(gammas.tolist())
    ]
    section(
        f"Empty maze: value-function error vs discount (in-place sweeps, float64, {elapsed:.1f} s for both backups)",
        [
            "gamma",
            "standard mean|V-V*|",
            "averaging mean|V-V*|",
            "standard MSE",
            "averaging MSE",
            "standard iters",
            "averaging iters",
            "standard diverged",
        ],
        rows,
        out,
        "maze_error_vs_discount",
    )

    iterations = 4000 if quick else 16000
    convergence = lectures.maze_convergence(1.0, iterations=iterations, record_every=50, dtype=DTYPE)
    recorded = convergence["standard"][0]
    shown = {50, 100, 200, 400, 800, 1600, 3200, 6400, 12800, recorded[-1]}
    rows = [
        [it, float(convergence["standard"][1][k]), float(convergence["averaging"][1][k])]
        for k, it in enumerate(recorded)
        if it in shown
    ]
    section(
        "Empty maze: error vs iterations, gamma = 1 (float64)",
        ["iteration", "standard mean|V-V*|", "averaging mean|V-V*|"],
        rows,
        out,
        "maze_convergence",
    )

    steps = lectures.wall_maze_steps(gammas[1:], dtype=DTYPE)
    rows = [
        [float(g), int(steps["standard"][i]), int(steps["averaging"][i]), int(steps["optimal"])]
        for i, g in enumerate(gammas[1:].tolist())
    ]
    section(
        "Wall maze (goal at (38, 25)): total greedy steps from all 2559 starts (capped at 1000 per start, float64)",
        ["gamma", "standard", "averaging", "optimal"],
        rows,
        out,
        "wall_maze_steps",
    )

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for update in ("averaging", "standard"):
        axes[0].semilogy(gammas, sweep[update]["mae"].clamp_min(1e-8), marker="o", label=f"{update} DP")
        its, errs = convergence[update]
        axes[1].semilogy(its, errs.clamp_min(1e-16), label=f"{update} DP")
        axes[2].plot(gammas[1:], steps[update], marker="o", label=f"{update} DP")
    axes[2].axhline(int(steps["optimal"]), color="k", ls=":", label="optimal")
    axes[0].set(xlabel="discount factor", ylabel="mean |V - V*|", title="Results in the empty maze")
    axes[1].set(
        xlabel="number of iterations",
        ylabel="mean |V - V*|",
        title="Convergence in the empty maze (gamma = 1, float64)",
    )
    axes[2].set(xlabel="discount factor", ylabel="total number of steps", title="Results in the wall maze")
    for ax in axes:
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "maze.png", dpi=110)
    plt.close(fig)


def init_sensitivity(out: Path, quick: bool) -> None:
    sensitivity = []
    for gamma in (0.5, 0.9):
        for sweep_kind in ("in_place", "synchronous"):
            for row in lectures.maze_init_sensitivity(
                gamma,
                draws=5 if quick else 10,
                max_iterations=2000 if quick else 5000,
                sweep=sweep_kind,
                dtype=DTYPE,
            ):
                sensitivity.append(
                    [
                        gamma,
                        sweep_kind,
                        row["update"],
                        row["scale"],
                        row["draws"],
                        row["converged"],
                        row["diverged"],
                        row["error_median"],
                        row["spread_between_draws"],
                    ]
                )
    section(
        "Empty maze: random initial parameters theta_0 ~ U[0, scale] (float64)",
        [
            "gamma",
            "sweep",
            "update",
            "scale",
            "draws",
            "converged",
            "diverged",
            "median mean|V-V*|",
            "max spread between draws",
        ],
        sensitivity,
        out,
        "maze_init_sensitivity",
    )


SENSITIVITY_HEADER = [
    "goal",
    "update",
    "scale",
    "draws",
    "converged",
    "diverged",
    "first divergence",
    "median divergence",
    "last divergence",
    "growth rate per iteration",
    "median mean|V-V*|",
    "max spread between draws",
]


def _sensitivity_rows(goal: str, rows: list[dict]) -> list[list]:
    return [
        [
            goal,
            r["update"],
            r["scale"],
            r["draws"],
            r["converged"],
            r["diverged"],
            r["diverged_at_first"],
            r["diverged_at_median"],
            r["diverged_at_last"],
            r["growth_rate"],
            r["error_median"],
            r["spread_between_draws"],
        ]
        for r in rows
    ]


def init_sensitivity_gamma1(out: Path, quick: bool) -> None:
    draws, iterations = (3, 25_000) if quick else (10, 30_000)
    rows = _sensitivity_rows(
        "corner (50, 50)",
        lectures.maze_init_sensitivity(1.0, draws=draws, max_iterations=iterations, dtype=DTYPE),
    )
    rows += _sensitivity_rows(
        "centre (25, 25)",
        lectures.maze_init_sensitivity(
            1.0,
            (10000.0,),
            draws=draws,
            max_iterations=iterations,
            layout=lectures.centre_goal_layout(),
            updates=("standard",),
            dtype=DTYPE,
        ),
    )
    section(
        f"Empty maze, gamma = 1: theta_0 ~ U[0, scale], in-place sweeps, {iterations} iterations, "
        "divergence when |theta| > 1e8 (float64)",
        SENSITIVITY_HEADER,
        rows,
        out,
        "maze_init_sensitivity_gamma1",
    )


def critical_scale(out: Path, quick: bool) -> None:
    draws = 5 if quick else 10
    rows = _sensitivity_rows(
        "corner (50, 50)",
        lectures.maze_init_sensitivity(
            1.0,
            (3000.0, 3250.0, 3500.0, 4000.0),
            draws=draws,
            max_iterations=40_000,
            updates=("standard",),
            dtype=DTYPE,
        ),
    )
    section(
        "Empty maze, gamma = 1: the initial scale at which standard DP starts to diverge "
        "(40,000 in-place iterations, float64)",
        SENSITIVITY_HEADER,
        rows,
        out,
        "maze_critical_scale",
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("results/lectures"))
    parser.add_argument("--quick", action="store_true", help="fewer steps and draws")
    parser.add_argument(
        "--only",
        default=",".join(SECTIONS),
        help=f"comma-separated sections, of {', '.join(SECTIONS + OPT_IN)} (default: all but {', '.join(OPT_IN)})",
    )
    args = parser.parse_args()
    only = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = sorted(set(only) - set(SECTIONS + OPT_IN))
    if unknown:
        parser.error(f"unknown sections {unknown}; known: {', '.join(SECTIONS + OPT_IN)}")
    torch.set_num_threads(1)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    print(f"# rltorch: the lectures' results\n\ncommand: python {' '.join(sys.argv)}")
    for name in SECTIONS + OPT_IN:
        if name in only:
            if name == "averaging_bias":
                averaging_bias(out)
            else:
                globals()[name](out, args.quick)
    figure = " and maze.png" if "maze" in only else ""
    print(f"\nwrote CSV tables{figure} to {out} in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
