"""Reproduce both lectures' results: prints tables, writes CSV tables and PNG figures.

    python scripts/reproduce_lectures.py [--out results/lectures] [--quick]

Deck 000: the cleaning robot (Q-iteration, Q-learning, SARSA). Deck 001: the averaging-bias
example, the divergence example, and the 51 x 51 maze experiments with a two-tiling CMAC.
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
        [["standard", values["standard"], "2"], ["averaging", values["averaging"], "5/3"]],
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
        "Divergence example (deck 001): online value iteration, diverges iff h > 1/(0.5 gamma - 0.25)",
        ["gamma", "h", "threshold", "must diverge", "update", "diverged fraction", "median max|theta|"],
        [
            [r.gamma, r.h, r.threshold, r.h > r.threshold, r.update, r.diverged_fraction, r.max_abs_theta]
            for r in rows
        ],
        out,
        "divergence",
    )


def maze(out: Path, quick: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gammas = torch.linspace(0, 1, 21)
    started = time.perf_counter()
    sweep = lectures.maze_discount_sweep(gammas)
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
        f"Empty maze: value-function error vs discount (in-place sweeps, {elapsed:.1f} s for both backups)",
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
    convergence = lectures.maze_convergence(1.0, iterations=iterations, record_every=50)
    recorded = convergence["standard"][0]
    shown = {50, 100, 200, 400, 800, 1600, 3200, 6400, 12800, recorded[-1]}
    rows = [
        [it, float(convergence["standard"][1][k]), float(convergence["averaging"][1][k])]
        for k, it in enumerate(recorded)
        if it in shown
    ]
    section(
        "Empty maze: error vs iterations, gamma = 1",
        ["iteration", "standard mean|V-V*|", "averaging mean|V-V*|"],
        rows,
        out,
        "maze_convergence",
    )

    sensitivity = []
    for gamma in (0.5, 0.9):
        for sweep_kind in ("in_place", "synchronous"):
            for row in lectures.maze_init_sensitivity(
                gamma, draws=5 if quick else 10, max_iterations=2000 if quick else 5000, sweep=sweep_kind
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
        "Empty maze: random initial parameters theta_0 ~ U[0, scale]",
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

    steps = lectures.wall_maze_steps(gammas[1:])
    rows = [
        [float(g), int(steps["standard"][i]), int(steps["averaging"][i]), int(steps["optimal"])]
        for i, g in enumerate(gammas[1:].tolist())
    ]
    section(
        "Wall maze: total greedy steps from all starts (capped at 1000 per start)",
        ["gamma", "standard", "averaging", "optimal"],
        rows,
        out,
        "wall_maze_steps",
    )

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for update in ("averaging", "standard"):
        axes[0].semilogy(gammas, sweep[update]["mae"].clamp_min(1e-8), marker="o", label=f"{update} DP")
        its, errs = convergence[update]
        axes[1].semilogy(its, errs.clamp_min(1e-8), label=f"{update} DP")
        axes[2].plot(gammas[1:], steps[update], marker="o", label=f"{update} DP")
    axes[2].axhline(int(steps["optimal"]), color="k", ls=":", label="optimal")
    axes[0].set(xlabel="discount factor", ylabel="mean |V - V*|", title="Results in the empty maze")
    axes[1].set(
        xlabel="number of iterations",
        ylabel="mean |V - V*|",
        title="Convergence in the empty maze (gamma = 1)",
    )
    axes[2].set(xlabel="discount factor", ylabel="total number of steps", title="Results in the wall maze")
    for ax in axes:
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "maze.png", dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=Path("results/lectures"))
    parser.add_argument("--quick", action="store_true", help="fewer steps and draws (about a minute)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    print(f"# rltorch: the lectures' results\n\ncommand: python {' '.join(sys.argv)}")
    cleaning_robot(out, args.quick)
    averaging_bias(out)
    divergence(out, args.quick)
    maze(out, args.quick)
    print(f"\nwrote CSV tables and maze.png to {out} in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
