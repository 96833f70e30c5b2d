"""Benchmark: the online actor-critic swinging up the DC-motor pendulum, over seeds; a Markdown table.

    python scripts/bench_dc_motor_actor_critic.py                  # 3 seeds of experiment=dc_motor_actor_critic
    python scripts/bench_dc_motor_actor_critic.py --quick          # 1 seed, a quarter of the steps, 20 starts
    python scripts/bench_dc_motor_actor_critic.py --compare-rules  # also the deck's Delta-weighted actor rule
    python scripts/bench_dc_motor_actor_critic.py --seeds 0 1 2 algo.gamma=0.99   # extra Hydra overrides
    python scripts/bench_dc_motor_actor_critic.py --seeds 10 11 --start-seed 777  # tuning: other judged starts

For each seed, ``experiment=dc_motor_actor_critic`` is trained with that seed (``logger=quiet``,
in a temporary directory; extra overrides come after). Reported per seed, from the training
summary: env steps, the seconds of simulated interaction (env steps x Ts = 5 ms, summed over the
copies), the training wall time (evaluation excluded), the final evaluation return and, under
``eval.keep_best`` (the preset), the env step of the kept policy: the evaluation (the preset: 64
starts near hanging down from the eval env's own generator, seed ``eval.seed``, 5 s each) with
the highest share held in the target set from 3 s to the end (``eval.success=held``), then the
highest return. The judged policy is that kept one (else the final one). Then the swing-up
success of the learned mean policy h(x) (the actor, no exploration), judged by
``rltorch.planning.fuzzy.dc_motor_swing_up``: over 100 starts near hanging down
(``dc_motor_starts``: theta within 0.2 rad of pi, |thetadot| <= 1 rad/s, generator seed
``DC_MOTOR_START_SEED`` = 4242, which training and evaluation never use; ``--start-seed``
another, for tuning), the fraction that reach |theta| < 0.1 rad and |thetadot| < 1 rad/s by 3 s
and stay there to the end of a 5 s episode; also the slowest settle time, the median |theta| over
the last second and the final policy's success. The goal: >= 99 % in every seed.

Writes the tables to results/bench_dc_motor_actor_critic.md.
"""

from __future__ import annotations

import argparse
import math
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from rltorch.envs import DCMotorPendulumEnv  # noqa: E402
from rltorch.planning.fuzzy import DC_MOTOR_START_SEED, dc_motor_swing_up  # noqa: E402
from rltorch.training import compose_config, load_run, train  # noqa: E402

EXPERIMENT = "dc_motor_actor_critic"
GOAL = 0.99  # the swing-up success every seed's judged policy should reach
RULES = {"CACLA": "algo.actor_rule=cacla", "deck (w = Delta)": "algo.actor_rule=deck"}


def mean_policy(parts):
    """The actor's mean h(x) as a callable state [n, 2] -> voltage [n, 1] (the observation is the state)."""
    actor = parts.algorithm.actor

    @torch.no_grad()
    def act(state: torch.Tensor) -> torch.Tensor:
        return actor.module(state.to(torch.float32)).to(torch.float64)

    return act


def run_seed(seed: int, overrides: list[str], starts: int, start_seed: int = DC_MOTOR_START_SEED) -> dict:
    cfg = compose_config(
        [
            f"experiment={EXPERIMENT}",
            f"seed={seed}",
            "logger=quiet",
            "checkpoint.every=0",
            "train.num_threads=1",
            *overrides,
        ]
    )
    with tempfile.TemporaryDirectory() as tmp:
        summary = train(cfg, Path(tmp) / "run")
        _, parts = load_run(Path(tmp) / "run", best=bool(cfg.eval.keep_best))
        _, final_parts = load_run(Path(tmp) / "run")
    stats = dc_motor_swing_up(mean_policy(parts), starts, seed=start_seed)
    final = dc_motor_swing_up(mean_policy(final_parts), starts, seed=start_seed)
    best = summary.get("best")
    dt = DCMotorPendulumEnv().dt
    return {
        "seed": seed,
        "env_steps": int(summary["env_steps"]),
        "simulated_s": int(summary["env_steps"]) * dt,
        "train_s": float(summary["train_wall_time_s"]),
        "eval_return": float(summary["eval"]["return_mean"]),
        "kept_step": int(best["env_steps"]) if best else None,
        "kept_train_s": float(best["train_wall_time_s"]) if best else None,
        "final_success": final.success_rate,
        "held_evaluations": sum(h.get("success_rate", 0.0) >= 0.9 for h in summary["eval_history"]),
        "evaluations": len(summary["eval_history"]),
        "success": stats.success_rate,
        "successes": int(stats.success.sum()),
        "starts": starts,
        "slowest_s": float(stats.reach_time[stats.success].max()) if stats.success.any() else math.nan,
        "offset": float(stats.final_error.median()),
    }


def table(rows: list[dict], label: str | None = None) -> list[str]:
    """The per-seed Markdown table."""
    first = "| rule " if label else ""
    lines = [
        f"{first}| seed | env steps | simulated s | training s | eval return | kept policy: env step "
        "(simulated s, training s) | swing-up success | slowest settle s | median offset rad "
        "| final policy's success | evaluations holding >= 90 % |",
        f"{'|:---' if label else ''}|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        slowest = "n/a" if not math.isfinite(row["slowest_s"]) else f"{row['slowest_s']:.2f}"
        lines.append(
            f"{f'| {label} ' if label else ''}| {row['seed']} | {row['env_steps']:,} | {row['simulated_s']:,.0f} | "
            f"{row['train_s']:.1f} | {row['eval_return']:,.0f} | "
            f"{kept(row)} | {row['successes']}/{row['starts']} "
            f"({row['success'] * 100:.0f} %) | {slowest} | {row['offset']:.3f} | {row['final_success'] * 100:.0f} % | "
            f"{row['held_evaluations']} of {row['evaluations']} |"
        )
    return lines


def kept(row: dict) -> str:
    """The kept policy's env step, simulated and training seconds ('final' without eval.keep_best)."""
    if row["kept_step"] is None:
        return "final"
    simulated = row["kept_step"] * DCMotorPendulumEnv().dt
    return f"{row['kept_step']:,} ({simulated:,.0f} s, {row['kept_train_s']:.1f} s)"


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--starts", type=int, default=100, help="swing-up starts per seed")
    parser.add_argument(
        "--start-seed",
        type=int,
        default=DC_MOTOR_START_SEED,
        help=f"generator seed of the judged starts (default {DC_MOTOR_START_SEED}, the benchmark's); "
        "tuning judges on another one, so the benchmark's starts stay unseen",
    )
    parser.add_argument("--quick", action="store_true", help="seed 0, a quarter of the steps, 20 starts")
    parser.add_argument(
        "--compare-rules", action="store_true", help="also train with the deck's actor rule (w = Delta)"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench_dc_motor_actor_critic.md")
    parser.add_argument("overrides", nargs="*", help=f"Hydra overrides of experiment={EXPERIMENT}")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    overrides = list(args.overrides)
    seeds, starts = args.seeds, args.starts
    if args.quick:
        steps = int(compose_config([f"experiment={EXPERIMENT}"]).train.total_steps) // 4
        overrides = [f"train.total_steps={steps}", *overrides]
        seeds, starts = seeds[:1], min(starts, 20)
    command = shlex.join(
        ["python", "scripts/bench_dc_motor_actor_critic.py", *(argv if argv is not None else sys.argv[1:])]
    )
    header = [
        f"command: `{command}`",
        "",
        f"experiment={EXPERIMENT}, logger=quiet, train.num_threads=1"
        f"{''.join(' ' + o for o in overrides)}; mean policy h(x); {starts} starts near hanging down "
        f"(dc_motor_starts, seed {args.start_seed}); success = |theta| < 0.1 rad and |thetadot| < 1 rad/s "
        "from some t <= 3 s to the end of 5 s; torch threads 1",
        "",
    ]
    print("\n".join(header), flush=True)
    started = time.perf_counter()
    rules = RULES if args.compare_rules else {"CACLA": None}
    results: dict[str, list[dict]] = {}
    for label, rule in rules.items():
        results[label] = []
        for seed in seeds:
            row = run_seed(seed, overrides + ([rule] if rule else []), starts, args.start_seed)
            results[label].append(row)
            print(
                f"{label} seed {seed}: {row['env_steps']} env steps, {row['train_s']:.1f} s training, "
                f"eval return {row['eval_return']:.0f}, swing-up {row['successes']}/{row['starts']} "
                f"(median offset {row['offset']:.3f} rad, slowest {row['slowest_s']:.2f} s; "
                f"final policy {row['final_success'] * 100:.0f} %), kept at {kept(row)}",
                flush=True,
            )
    lines = [*header]
    for label, rows in results.items():
        lines += table(rows, label if args.compare_rules else None)
        med = statistics.median(r["success"] for r in rows)
        lines += [
            "",
            f"{label}: median success {med * 100:.0f} %; goal (>= {GOAL * 100:.0f} % in every seed) "
            f"{'met' if all(r['success'] >= GOAL for r in rows) else 'not met'} "
            f"({sum(r['success'] >= GOAL for r in rows)}/{len(rows)} seeds at >= {GOAL * 100:.0f} %, "
            f"{sum(r['success'] == 1.0 for r in rows)} at 100 %; final policies: "
            f"{sum(r['final_success'] >= GOAL for r in rows)} at >= {GOAL * 100:.0f} %)",
            "",
        ]
    lines.append(f"total wall time {time.perf_counter() - started:.0f} s")
    text = "\n".join(lines[len(header) :])
    print("\n" + text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"\nwrote {args.out}")
    return [row for rows in results.values() for row in rows]


if __name__ == "__main__":
    main()
