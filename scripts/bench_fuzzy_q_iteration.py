"""Benchmark: fuzzy Q-iteration on the two pendulums, across grid resolutions and action counts.

    python scripts/bench_fuzzy_q_iteration.py            # full: 11..81 cores per dimension, 3/5/9 actions
    python scripts/bench_fuzzy_q_iteration.py --quick    # 11 and 21 cores, 3 and 5 actions, 20 episodes

For each grid (n x n cores over the env's state box) and action count M, plans with
``fuzzy_q_iteration`` (samples at the cores, the env's own batched model, single thread) and
reports the sweeps and seconds to converge (relative change <= tol), then

- Pendulum-v1 twin: the greedy policy's mean undiscounted return on gymnasium's own
  Pendulum-v1 over unseen starts (seed ``PENDULUM_EVAL_SEED``, 200 steps), beside zero torque;
- DC-motor pendulum (deck 000, Ts = 5 ms, 3 V): the swing-up success rate over 100 starts near
  hanging down (seed ``DC_MOTOR_START_SEED``): |theta| < 0.1 rad and |thetadot| < 1 rad/s from
  some t <= 3 s to the end of a 5 s episode; the mean settle time of the successes and the mean
  |theta| over the last second (the closed loop's steady offset).

Prints Markdown tables, writes them to results/bench_fuzzy_q_iteration.md and the figure
(return / success / offset vs resolution) to results/fuzzy_q_iteration.png.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rltorch.envs import DCMotorPendulumEnv, TorchPendulumEnv  # noqa: E402
from rltorch.planning.fuzzy import (  # noqa: E402
    DC_MOTOR_START_SEED,
    PENDULUM_EVAL_SEED,
    dc_motor_swing_up,
    fuzzy_q_iteration,
    pendulum_v1_returns,
)

ROOT = Path(__file__).resolve().parents[1]


def parse_args():
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--grids", type=int, nargs="+", default=[11, 21, 41, 81], help="cores per dimension")
    parser.add_argument("--actions", type=int, nargs="+", default=[3, 5, 9], help="discrete actions M")
    parser.add_argument("--pendulum-gamma", type=float, default=0.99)
    parser.add_argument("--pendulum-substeps", type=int, nargs="+", default=[1])
    parser.add_argument("--dc-gamma", type=float, default=0.98, help="per 5 ms step (the env's discount)")
    parser.add_argument(
        "--dc-substeps", type=int, nargs="+", default=[1, 2], help="RK4 steps of 5 ms per decision"
    )
    parser.add_argument("--episodes", type=int, default=100, help="Pendulum-v1 evaluation episodes")
    parser.add_argument("--starts", type=int, default=100, help="DC-motor swing-up starts")
    parser.add_argument("--tol", type=float, default=1e-6)
    parser.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--quick", action="store_true", help="11 and 21 cores, 3 and 5 actions, 20 episodes/starts"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench_fuzzy_q_iteration.md")
    parser.add_argument("--figure", type=Path, default=ROOT / "results" / "fuzzy_q_iteration.png")
    args = parser.parse_args()
    if args.quick:
        args.grids, args.actions, args.episodes, args.starts = [11, 21], [3, 5], 20, 20
    return args


def pendulum_rows(args, dtype):
    env = TorchPendulumEnv()
    rows = []
    for substeps in args.pendulum_substeps:
        for n in args.grids:
            for m in args.actions:
                result = fuzzy_q_iteration(
                    env, n, m, args.pendulum_gamma, tol=args.tol, substeps=substeps, dtype=dtype
                )
                started = time.perf_counter()
                returns = pendulum_v1_returns(result, args.episodes)
                rows.append(
                    dict(
                        n=n,
                        m=m,
                        substeps=substeps,
                        sweeps=int(result.iterations),
                        converged=bool(result.converged),
                        seconds=result.seconds,
                        ret=float(returns.mean()),
                        std=float(returns.std()),
                        eval_seconds=time.perf_counter() - started,
                    )
                )
                print("pendulum", rows[-1], flush=True)
    return rows


def dc_rows(args, dtype):
    env = DCMotorPendulumEnv(dtype=torch.float64)
    rows = []
    for substeps in args.dc_substeps:
        for n in args.grids:
            for m in args.actions:
                result = fuzzy_q_iteration(
                    env, n, m, args.dc_gamma, tol=args.tol, substeps=substeps, dtype=dtype
                )
                started = time.perf_counter()
                stats = dc_motor_swing_up(result, args.starts, env=env)
                reach = stats.reach_time[stats.success]
                rows.append(
                    dict(
                        n=n,
                        m=m,
                        substeps=substeps,
                        sweeps=int(result.iterations),
                        converged=bool(result.converged),
                        seconds=result.seconds,
                        success=stats.success_rate,
                        reach=float(reach.mean()) if reach.numel() else math.nan,
                        offset=float(stats.final_error.mean()),
                        eval_seconds=time.perf_counter() - started,
                    )
                )
                print("dc_motor", rows[-1], flush=True)
    return rows


def markdown(args, pendulum, dc, zero_return, header) -> str:
    lines = [header, ""]
    lines += [
        f"**Pendulum-v1 twin** (gamma {args.pendulum_gamma}, dt 0.05 s; return = mean +- std over "
        f"{args.episodes} gymnasium Pendulum-v1 episodes, seed {PENDULUM_EVAL_SEED}; zero torque: "
        f"{zero_return:.1f})",
        "",
        "| cores | actions | substeps | sweeps | converged | plan s | Pendulum-v1 return |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in pendulum:
        lines.append(
            f"| {r['n']} x {r['n']} | {r['m']} | {r['substeps']} | {r['sweeps']} | {'yes' if r['converged'] else 'no'} "
            f"| {r['seconds']:.2f} | {r['ret']:.1f} +- {r['std']:.1f} |"
        )
    lines += [
        "",
        f"**DC-motor pendulum** (gamma {args.dc_gamma} per 5 ms step, 3 V; {args.starts} starts near "
        f"hanging down, seed {DC_MOTOR_START_SEED}; success = |theta| < 0.1, |thetadot| < 1 from "
        "t <= 3 s to 5 s; offset = mean |theta| over the last second)",
        "",
        "| cores | actions | decision every | sweeps | converged | plan s | swing-up success | settle s | offset rad |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in dc:
        reach = "-" if math.isnan(r["reach"]) else f"{r['reach']:.2f}"
        lines.append(
            f"| {r['n']} x {r['n']} | {r['m']} | {5 * r['substeps']} ms | {r['sweeps']} "
            f"| {'yes' if r['converged'] else 'no'} | {r['seconds']:.2f} | {100 * r['success']:.0f} % "
            f"| {reach} | {r['offset']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def figure(args, pendulum, dc, zero_return, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for substeps in args.pendulum_substeps:
        for m in args.actions:
            rows = [r for r in pendulum if r["m"] == m and r["substeps"] == substeps]
            label = f"{m} actions" + (f", {substeps} substeps" if len(args.pendulum_substeps) > 1 else "")
            axes[0].plot([r["n"] for r in rows], [r["ret"] for r in rows], "o-", label=label)
    axes[0].axhline(zero_return, color="grey", ls="--", label="zero torque")
    axes[0].set(title="Pendulum-v1: greedy return", ylabel="mean return (gymnasium)")
    for substeps in args.dc_substeps:
        for m in args.actions:
            rows = [r for r in dc if r["m"] == m and r["substeps"] == substeps]
            label = f"{m} actions, every {5 * substeps} ms"
            xs = [r["n"] for r in rows]
            axes[1].plot(xs, [100 * r["success"] for r in rows], "o-", label=label)
            axes[2].plot(xs, [r["offset"] for r in rows], "o-", label=label)
    axes[1].set(title="DC-motor pendulum: swing-up success", ylabel="success rate (%)", ylim=(-5, 105))
    axes[2].axhline(0.1, color="grey", ls="--", label="|theta| < 0.1 target")
    axes[2].set(title="DC-motor: steady offset (last 1 s)", ylabel="mean |theta| (rad)", yscale="log")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xticks(args.grids, [str(n) for n in args.grids])
        ax.minorticks_off()
        ax.set_xlabel("cores per dimension (n x n grid)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Fuzzy Q-iteration: the averaging bias shrinks with the grid resolution")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    header = (
        f"command: python {' '.join(sys.argv)}\n\ntorch {torch.__version__}, threads "
        f"{torch.get_num_threads()}, dtype {args.dtype}, tol {args.tol}"
    )
    print(header, flush=True)
    started = time.perf_counter()
    zero_return = float(pendulum_v1_returns(lambda s: torch.zeros(s.shape[0], 1), args.episodes).mean())
    pendulum = pendulum_rows(args, dtype)
    dc = dc_rows(args, dtype)
    text = markdown(args, pendulum, dc, zero_return, header)
    text += f"\ntotal wall time {time.perf_counter() - started:.0f} s\n"
    print("\n" + text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    figure(args, pendulum, dc, zero_return, args.figure)
    print(f"wrote {args.out} and {args.figure}")


if __name__ == "__main__":
    main()
