"""Benchmark: the best averaging Q-learner vs the standard network on Gymnasium's Pendulum-v1.

    python scripts/bench_averaging.py [--seeds 0 1 2] [--steps 50000] [--quick]

Evaluated as ``scripts/bench_learning.py`` does: every 1,000 env steps, 10 deterministic episodes
(the run's evaluation env, the same starts each time). Per setting and seed: env steps until the
mean evaluation return first reaches -200 ('not reached' otherwise), the best and the final
evaluation return, and the training wall time (evaluation excluded). Writes the table to
results/averaging/bench_averaging.md and the learning curves (eval return vs env steps, per seed)
to results/averaging/learning_curves.png. One thread, one run at a time, in this process.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

THRESHOLD = -200.0
EVAL_EVERY = 1000
EVAL_EPISODES = 10
OUT_DIR = ROOT / "results" / "averaging"
SETTINGS = {
    "averaging (experiment=averaging_prototype)": ["experiment=averaging_prototype", "env=gym_pendulum"],
    "standard (experiment=gym_pendulum_mlp)": ["experiment=gym_pendulum_mlp"],
}


def run(overrides: list[str], seed: int, steps: int, run_dir: Path) -> dict:
    from rltorch.training import compose_config, train

    cfg = compose_config(
        overrides
        + [
            f"seed={seed}",
            f"train.total_steps={steps}",
            f"eval.every={EVAL_EVERY}",
            f"eval.episodes={EVAL_EPISODES}",
            "logger=quiet",
            "logger.video=false",
            "logger.histograms_every=0",
            "logger.surfaces_every=0",
            "logger.progress=false",
            f"checkpoint.every={steps}",
        ]
    )
    summary = train(cfg, run_dir)
    history = [(int(e["env_steps"]), float(e["return_mean"])) for e in summary["eval_history"]]
    reached = next((step for step, value in history if value >= THRESHOLD), None)
    return {
        "seed": seed,
        "steps_to": reached,
        "best": max(value for _, value in history),
        "final": history[-1][1],
        "train_seconds": float(summary["train_wall_time_s"]),
        "history": history,
    }


def table(results: dict[str, list[dict]]) -> str:
    lines = [
        "| setting | seed | env steps to -200 | best eval return | final eval return | train wall s |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for setting, rows in results.items():
        for row in rows:
            reached = "not reached" if row["steps_to"] is None else f"{row['steps_to']:,}"
            lines.append(
                f"| {setting} | {row['seed']} | {reached} | {row['best']:.1f} | {row['final']:.1f} | "
                f"{row['train_seconds']:.0f} |"
            )
    for setting, rows in results.items():
        hits = sum(row["steps_to"] is not None for row in rows)
        lines.append(f"\n{setting}: -200 reached in {hits}/{len(rows)} seeds")
    return "\n".join(lines)


def plot(results: dict[str, list[dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = sorted({row["seed"] for rows in results.values() for row in rows})
    figure, axes = plt.subplots(1, len(seeds), figsize=(5 * len(seeds), 4), sharey=True, squeeze=False)
    for axis, seed in zip(axes[0], seeds):
        for setting, rows in results.items():
            for row in rows:
                if row["seed"] == seed:
                    steps, values = zip(*row["history"])
                    axis.plot(steps, values, label=setting)
        axis.axhline(THRESHOLD, color="gray", linestyle="--", linewidth=1)
        axis.set_title(f"Pendulum-v1, seed {seed}")
        axis.set_xlabel("env steps")
    axes[0][0].set_ylabel(f"eval return ({EVAL_EPISODES} episodes)")
    axes[0][-1].legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=50_000, help="env steps per run")
    parser.add_argument("--quick", action="store_true", help="one seed, 3,000 steps: the plumbing only")
    args = parser.parse_args()
    seeds, steps = (args.seeds[:1], 3_000) if args.quick else (args.seeds, args.steps)
    torch.set_num_threads(1)
    header = (
        f"command: python {' '.join(sys.argv)}\ntorch {torch.__version__}, 1 thread, eval every {EVAL_EVERY} "
        f"steps x {EVAL_EPISODES} deterministic episodes; wall time excludes evaluation\n"
    )
    print(header, flush=True)
    results: dict[str, list[dict]] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for setting, overrides in SETTINGS.items():
            for seed in seeds:
                row = run(overrides, seed, steps, Path(tmp) / f"{overrides[0].split('=')[1]}-{seed}")
                results.setdefault(setting, []).append(row)
                print(
                    json.dumps({k: v for k, v in row.items() if k != "history"} | {"setting": setting}),
                    flush=True,
                )
    text = f"{header}\n{table(results)}\n\ntotal wall time {time.perf_counter() - started:.0f} s\n"
    print(text)
    if not args.quick:
        OUT_DIR.mkdir(parents=True, exist_ok=True)
        (OUT_DIR / "bench_averaging.md").write_text(text)
        (OUT_DIR / "bench_averaging.json").write_text(json.dumps(results))
        plot(results, OUT_DIR / "learning_curves.png")


if __name__ == "__main__":
    main()
