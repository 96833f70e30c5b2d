"""Benchmark: learning on Gymnasium's Pendulum-v1, rltorch vs Stable-Baselines3 SAC; prints a table.

    python scripts/bench_learning.py [--seeds 0 1 2] [--steps 50000] [--sac-steps 20000]

Every 1,000 env steps each learner is evaluated with 10 deterministic episodes. Reported per run:
env steps and training wall time (evaluation time excluded, for both) until the mean evaluation
return first reaches -200, and the return at the end (50k steps for rltorch). rltorch runs standard
and averaging neural Q-learning with replay (``experiment=gym_pendulum_mlp`` and
``experiment=averaging_mlp env=gym_pendulum``); SAC uses SB3's defaults with learning_rate 1e-3
and learning_starts 100 (needs the ``bench`` extra: ``pip install -c constraints.txt -e .[bench]``).
Everything runs single-threaded, one run at a time, in this process, so the wall-time ratio is
measured side by side.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from scripts.worker import fmt  # noqa: E402

THRESHOLD = -200.0
EVAL_EVERY = 1000
EVAL_EPISODES = 10


def first_reaching(history: list[dict], threshold: float, time_key: str) -> tuple[int | None, float | None]:
    for entry in history:
        if entry["return_mean"] >= threshold:
            return int(entry["env_steps"]), float(entry[time_key])
    return None, None


def run_rltorch(update: str, seed: int, steps: int, out: Path) -> dict:
    from rltorch.training import compose_config, train

    experiment = (
        ["experiment=gym_pendulum_mlp"]
        if update == "standard"
        else ["experiment=averaging_mlp", "env=gym_pendulum"]
    )
    cfg = compose_config(
        experiment
        + [
            f"seed={seed}",
            f"train.total_steps={steps}",
            f"eval.every={EVAL_EVERY}",
            f"eval.episodes={EVAL_EPISODES}",
            "logger.video=false",
            "logger.histograms_every=0",
            "logger.surfaces_every=0",
            "logger.progress=false",
            f"checkpoint.every={steps}",
        ]
    )
    summary = train(cfg, out / f"rltorch-{update}-{seed}")
    steps_to, seconds_to = first_reaching(summary["eval_history"], THRESHOLD, "train_wall_time_s")
    return {
        "learner": f"rltorch {update} Q (MLP, replay)",
        "seed": seed,
        "steps_to": steps_to,
        "seconds_to": seconds_to,
        "final_return": summary["eval"]["return_mean"],
        "final_steps": summary["env_steps"],
        "train_seconds": summary["train_wall_time_s"],
    }


def run_sac(seed: int, max_steps: int) -> dict:
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    eval_env = gym.make("Pendulum-v1")

    def evaluate(model) -> float:
        returns = []
        for episode in range(EVAL_EPISODES):
            obs, _ = eval_env.reset(seed=10_000 + episode)
            done, total = False, 0.0
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = eval_env.step(action)
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
        return float(np.mean(returns))

    class EvalAndStop(BaseCallback):
        def __init__(self):
            super().__init__()
            self.history, self.eval_seconds, self.started = [], 0.0, time.perf_counter()

        def _on_step(self) -> bool:
            if self.num_timesteps % EVAL_EVERY:
                return True
            began = time.perf_counter()
            value = evaluate(self.model)
            self.eval_seconds += time.perf_counter() - began
            train_seconds = time.perf_counter() - self.started - self.eval_seconds
            self.history.append(
                {"env_steps": self.num_timesteps, "return_mean": value, "train_wall_time_s": train_seconds}
            )
            return value < THRESHOLD

    model = SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), learning_rate=1e-3, learning_starts=100, seed=seed, verbose=0
    )
    callback = EvalAndStop()
    model.learn(total_timesteps=max_steps, callback=callback)
    steps_to, seconds_to = first_reaching(callback.history, THRESHOLD, "train_wall_time_s")
    last = callback.history[-1]
    return {
        "learner": "SB3 SAC (defaults, lr 1e-3, learning_starts 100)",
        "seed": seed,
        "steps_to": steps_to,
        "seconds_to": seconds_to,
        "final_return": last["return_mean"],
        "final_steps": last["env_steps"],
        "train_seconds": last["train_wall_time_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=50_000, help="rltorch env steps per run")
    parser.add_argument(
        "--sac-steps", type=int, default=20_000, help="SAC stops at -200 or after this many steps"
    )
    parser.add_argument("--skip-sac", action="store_true")
    parser.add_argument("--updates", nargs="+", default=["standard", "averaging"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"command: python {' '.join(sys.argv)}\ntorch {torch.__version__}, 1 thread, eval every {EVAL_EVERY} "
        f"steps x {EVAL_EPISODES} deterministic episodes; times exclude evaluation\n",
        flush=True,
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for update in args.updates:
            for seed in args.seeds:
                rows.append(run_rltorch(update, seed, args.steps, Path(tmp)))
                print(rows[-1], flush=True)
        if not args.skip_sac:
            for seed in args.seeds:
                rows.append(run_sac(seed, args.sac_steps))
                print(rows[-1], flush=True)
    print("\n| learner | seed | env steps to -200 | train seconds to -200 | final return | at steps |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in rows:
        print(
            f"| {row['learner']} | {row['seed']} | {fmt(row['steps_to'], 'd')} | {fmt(row['seconds_to'], '.1f')} | "
            f"{row['final_return']:.1f} | {row['final_steps']} |"
        )
    medians = {}
    for learner in dict.fromkeys(r["learner"] for r in rows):
        times = [r["seconds_to"] for r in rows if r["learner"] == learner and r["seconds_to"] is not None]
        steps = [r["steps_to"] for r in rows if r["learner"] == learner and r["steps_to"] is not None]
        reached = sum(r["learner"] == learner and r["seconds_to"] is not None for r in rows)
        medians[learner] = statistics.median(times) if times else None
        print(
            f"\n{learner}: reached -200 in {reached}/{len(args.seeds)} runs; median "
            f"{fmt(statistics.median(steps) if steps else None, '.0f')} steps, {fmt(medians[learner], '.1f')} s"
        )
    sac = next((v for k, v in medians.items() if k.startswith("SB3")), None)
    for learner, seconds in medians.items():
        if sac and seconds and not learner.startswith("SB3"):
            print(f"wall-time ratio {learner} / SAC to -200: {seconds / sac:.2f} (goal <= 0.5)")


if __name__ == "__main__":
    main()
