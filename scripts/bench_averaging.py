"""Benchmark: the best averaging Q-learner vs the standard network on Gymnasium's Pendulum-v1.

    python scripts/bench_averaging.py [--seeds 0 1 2] [--steps 50000] [--quick] [--time-updates]

Evaluated as ``scripts/bench_learning.py`` does: every 1,000 env steps, 10 deterministic episodes
(the run's evaluation env, the same starts each time). Per setting and seed: env steps until the
mean evaluation return first reaches -200 ('not reached' otherwise), the best and the final
evaluation return, the final (deployed) policy's mean return judged on start states neither
training nor evaluation saw (``JUDGE_SEEDS``: 100 Gymnasium Pendulum-v1 resets with seeds
10,000-10,099, greedy, 200 steps), the same judgement of the kept policy (``eval.keep_best``: the
best of those evaluations, chosen on the evaluation starts, so the judged starts stay unseen; it
does not change training), and the training wall time (evaluation excluded). Writes the table to
results/averaging/bench_averaging.md and the learning curves (eval return vs env steps, per seed)
to results/averaging/learning_curves.png. One thread, one run at a time, in this process.
``--time-updates`` only times one update (loss, backward, optimizer and target step on a fixed
batch of 256, best of 3 x 400) of each setting, with the averaging trunk training and frozen.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

THRESHOLD = -200.0
EVAL_EVERY = 1000
EVAL_EPISODES = 10
JUDGE_SEEDS = range(10_000, 10_100)
OUT_DIR = ROOT / "results" / "averaging"
SETTINGS = {
    "averaging (experiment=averaging_prototype)": ["experiment=averaging_prototype", "env=gym_pendulum"],
    "standard (experiment=gym_pendulum_mlp)": ["experiment=gym_pendulum_mlp"],
}


@torch.no_grad()
def judge(algorithm, seeds=JUDGE_SEEDS) -> np.ndarray:
    """Returns of the greedy policy on Gymnasium Pendulum-v1 reset with each seed (one env per seed)."""
    import gymnasium as gym

    envs = [gym.make("Pendulum-v1") for _ in seeds]
    observation = np.stack([env.reset(seed=int(seed))[0] for env, seed in zip(envs, seeds, strict=True)])
    returns = np.zeros(len(envs))
    for _ in range(envs[0].spec.max_episode_steps):
        _, torque = algorithm.value_and_action(torch.as_tensor(observation, dtype=torch.float32))
        steps = [env.step(u) for env, u in zip(envs, torque.reshape(len(envs), -1).numpy(), strict=True)]
        observation = np.stack([step[0] for step in steps])
        returns += np.array([step[1] for step in steps])
    return returns


def run(overrides: list[str], seed: int, steps: int, run_dir: Path) -> dict:
    from rltorch.training import compose_config, load_run, train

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
            "eval.keep_best=true",
        ]
    )
    summary = train(cfg, run_dir)
    history = [(int(e["env_steps"]), float(e["return_mean"])) for e in summary["eval_history"]]
    reached = next((step for step, value in history if value >= THRESHOLD), None)
    judged = judge(load_run(run_dir)[1].algorithm)
    kept = judge(load_run(run_dir, best=True)[1].algorithm)
    return {
        "seed": seed,
        "steps_to": reached,
        "best": max(value for _, value in history),
        "final": history[-1][1],
        "judged": float(judged.mean()),
        "judged_failed": int((judged < -400).sum()),
        "kept_step": int(summary["best"]["env_steps"]),
        "kept_judged": float(kept.mean()),
        "kept_failed": int((kept < -400).sum()),
        "train_seconds": float(summary["train_wall_time_s"]),
        "history": history,
    }


def time_updates(overrides: list[str], repeats: int = 400) -> float:
    """Milliseconds per ``algorithm.update`` on a fixed batch of 256 Pendulum transitions."""
    from tensordict import TensorDict

    from rltorch.training import compose_config
    from rltorch.training.parts import build_parts

    torch.manual_seed(0)
    algorithm = build_parts(compose_config([*overrides, "train.num_threads=1"]), env_seed=0).algorithm
    generator = torch.Generator().manual_seed(0)
    angle = torch.rand(256, generator=generator) * 2 * torch.pi - torch.pi
    observation = torch.stack([angle.cos(), angle.sin(), torch.rand(256, generator=generator) * 16 - 8], -1)
    batch = TensorDict(
        {
            "observation": observation,
            "action": torch.randint(0, algorithm.info.num_actions, (256,), generator=generator),
            "next": {
                "observation": observation.flip(0),
                "reward": -torch.rand(256, 1, generator=generator),
                "terminated": torch.zeros(256, 1, dtype=torch.bool),
                "done": torch.zeros(256, 1, dtype=torch.bool),
            },
        },
        [256],
    )
    for _ in range(50):
        algorithm.update(batch.clone())
    best = float("inf")
    for _ in range(3):
        started = time.perf_counter()
        for _ in range(repeats):
            algorithm.update(batch.clone())
        best = min(best, (time.perf_counter() - started) / repeats * 1e3)
    return best


def table(results: dict[str, list[dict]]) -> str:
    lines = [
        "| setting | seed | env steps to -200 | best eval return | final eval return | "
        f"judged: final policy on {len(JUDGE_SEEDS)} unseen starts (< -400) "
        "| kept policy (eval.keep_best): env step, judged (< -400) | train wall s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for setting, rows in results.items():
        for row in rows:
            reached = "not reached" if row["steps_to"] is None else f"{row['steps_to']:,}"
            lines.append(
                f"| {setting} | {row['seed']} | {reached} | {row['best']:.1f} | {row['final']:.1f} | "
                f"{row['judged']:.1f} ({row['judged_failed']}) | {row['kept_step']:,}: {row['kept_judged']:.1f} "
                f"({row['kept_failed']}) | {row['train_seconds']:.0f} |"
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
    parser.add_argument("--time-updates", action="store_true", help="only time one update of each setting")
    args = parser.parse_args()
    if args.time_updates:
        torch.set_num_threads(1)
        averaging = SETTINGS["averaging (experiment=averaging_prototype)"]
        cases = {
            "averaging, trunk training": averaging,
            "averaging, trunk frozen": [*averaging, "approximator.trunk_updates=1"],
            "standard": SETTINGS["standard (experiment=gym_pendulum_mlp)"],
        }
        for name, overrides in cases.items():
            print(f"{name}: {time_updates(overrides):.2f} ms per update", flush=True)
        return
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
