"""Benchmark: the actor-critics against Stable-Baselines3 on Gymnasium's Pendulum-v1; prints a table.

    python scripts/bench_actor_critic.py [--seeds 0 1 2] [--learners online replay rltorch_sac sac ddpg]

Every learner runs in its own process, one after another, single-threaded, so start-up and
training time are measured side by side on the same machine. Each is evaluated every 1,000 env
steps with 10 deterministic episodes from fixed start states and stops at the first evaluation
whose mean return is >= -200 (the stopping rule). Reported per run:

- env steps and seconds until then: ``startup`` (process start to the first env step: the
  interpreter, imports, env and network construction; rltorch's summary ``startup_s``, the same
  clock for SB3), ``train`` (from the first env step, evaluation time excluded)
  and ``whole`` = startup + train;
- ``judged``: the stopped policy's mean return on 20 other start states, which neither the
  training nor the stopping rule saw, on gymnasium's own Pendulum-v1 (reset seeds 50,000-50,019).

Learners: ``online`` is rltorch's online actor-critic (``experiment=pendulum_actor_critic``,
trained on the batched torch twin of Pendulum-v1; its stopping evaluation runs on the twin from
10 fixed start states); ``replay`` its replay form (``experiment=pendulum_actor_critic_replay``,
DDPG on gymnasium's Pendulum-v1); ``rltorch_sac`` rltorch's soft actor-critic
(``experiment=pendulum_sac``, on gymnasium's Pendulum-v1); ``sac`` SB3 SAC (defaults,
learning_rate 1e-3); ``ddpg`` SB3 DDPG with rl-zoo's Pendulum-v1 settings (gamma 0.98, buffer
2e5, learning_starts 1e4, Gaussian action noise 0.1, net [400, 300]). SB3's stopping evaluation
uses gymnasium resets with seeds 10,000-10,009. SB3 needs the ``bench`` extra (``pip install -c
constraints.txt -e .[bench]``).
"""

from __future__ import annotations

import time

PROCESS_START = time.time()

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scripts.worker import fmt, run_worker  # noqa: E402

THRESHOLD = -200.0
EVAL_EVERY = 1000
EVAL_EPISODES = 10
JUDGE_SEEDS = range(50_000, 50_020)
PRESETS = {
    "online": ["experiment=pendulum_actor_critic"],
    "replay": ["experiment=pendulum_actor_critic_replay"],
    "rltorch_sac": ["experiment=pendulum_sac"],
}
NAMES = {
    "online": "rltorch online actor-critic (experiment=pendulum_actor_critic)",
    "replay": "rltorch replay actor-critic, DDPG (experiment=pendulum_actor_critic_replay)",
    "rltorch_sac": "rltorch SAC, MLP 64 x 64 (experiment=pendulum_sac)",
    "sac": "SB3 SAC (defaults, learning_rate 1e-3)",
    "ddpg": "SB3 DDPG (rl-zoo: gamma 0.98, buffer 2e5, learning_starts 1e4, noise 0.1, [400, 300])",
}


def judge(act) -> float:
    """Mean return of ``act(obs) -> action`` on gymnasium's Pendulum-v1 from 20 unseen start states."""
    import gymnasium as gym
    import numpy as np

    env = gym.make("Pendulum-v1")
    returns = []
    for seed in JUDGE_SEEDS:
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(
                np.asarray(act(obs), dtype=np.float32).reshape(1)
            )
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def worker_rltorch(learner: str, seed: int, max_steps: int, out: Path) -> dict:
    import torch

    from rltorch.training import compose_config, load_run, train

    torch.set_num_threads(1)
    cfg = compose_config(
        PRESETS[learner]
        + [
            f"seed={seed}",
            f"train.total_steps={max_steps}",
            f"train.stop_return={THRESHOLD}",
            f"eval.every={EVAL_EVERY}",
            f"eval.episodes={EVAL_EPISODES}",
            "logger=quiet",
            f"checkpoint.every={max_steps}",
        ]
    )
    summary = train(cfg, out)
    finished = time.time()
    _, parts = load_run(out)
    actor = parts.algorithm.eval_policy.module
    with torch.no_grad():
        judged = judge(lambda obs: actor(torch.as_tensor(obs, dtype=torch.float32)).numpy())
    startup = summary["startup_s"]  # process start (the interpreter's own included) to the first env step
    if startup is None:
        startup = finished - PROCESS_START - summary["wall_time_s"]
    hit = next((h for h in summary["eval_history"] if h["return_mean"] >= THRESHOLD), None)
    return {
        "steps_to": hit and hit["env_steps"],
        "startup_s": startup,
        "train_s": hit and hit["train_wall_time_s"],
        "final_steps": summary["env_steps"],
        "final_return": summary["eval"]["return_mean"],
        "judged": judged,
    }


def worker_sb3(learner: str, seed: int, max_steps: int) -> dict:
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DDPG, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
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
            self.history, self.eval_seconds = [], 0.0

        def _on_training_start(self) -> None:
            self.started = time.perf_counter()
            from rltorch.training.metrics import seconds_since_process_start

            since_start = seconds_since_process_start()  # the same clock as rltorch's startup_s
            self.startup = time.time() - PROCESS_START if since_start is None else since_start

        def _on_step(self) -> bool:
            if self.num_timesteps % EVAL_EVERY:
                return True
            began = time.perf_counter()
            value = evaluate(self.model)
            self.eval_seconds += time.perf_counter() - began
            train_seconds = time.perf_counter() - self.started - self.eval_seconds
            self.history.append(
                {"env_steps": self.num_timesteps, "return_mean": value, "train_s": train_seconds}
            )
            return value < THRESHOLD

    env = gym.make("Pendulum-v1")
    if learner == "sac":
        model = SAC("MlpPolicy", env, learning_rate=1e-3, seed=seed, verbose=0)
    else:
        noise = NormalActionNoise(mean=np.zeros(1), sigma=0.1 * np.ones(1))
        model = DDPG(
            "MlpPolicy",
            env,
            gamma=0.98,
            buffer_size=200_000,
            learning_starts=10_000,
            action_noise=noise,
            gradient_steps=1,
            train_freq=1,
            learning_rate=1e-3,
            policy_kwargs={"net_arch": [400, 300]},
            seed=seed,
            verbose=0,
        )
    callback = EvalAndStop()
    model.learn(total_timesteps=max_steps, callback=callback)
    hit = next((h for h in callback.history if h["return_mean"] >= THRESHOLD), None)
    judged = judge(lambda obs: model.predict(obs, deterministic=True)[0])
    return {
        "steps_to": hit and hit["env_steps"],
        "startup_s": callback.startup,
        "train_s": hit and hit["train_s"],
        "final_steps": callback.history[-1]["env_steps"],
        "final_return": callback.history[-1]["return_mean"],
        "judged": judged,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--learners",
        nargs="+",
        default=["online", "replay", "rltorch_sac", "sac", "ddpg"],
        choices=list(NAMES),
    )
    parser.add_argument("--max-steps", type=int, default=0, help="per-learner cap (0: the learner's default)")
    parser.add_argument("--worker", choices=list(NAMES), help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    caps = {"online": 6_000_000, "replay": 30_000, "rltorch_sac": 20_000, "sac": 20_000, "ddpg": 40_000}
    if args.worker:
        cap = args.max_steps or caps[args.worker]
        if args.worker in PRESETS:
            with tempfile.TemporaryDirectory() as tmp:
                result = worker_rltorch(args.worker, args.seed, cap, Path(tmp) / "run")
        else:
            result = worker_sb3(args.worker, args.seed, cap)
        args.result.write_text(json.dumps(result))
        return

    print(f"command: python {' '.join(sys.argv)}")
    print(
        f"eval every {EVAL_EVERY} env steps x {EVAL_EPISODES} deterministic episodes, stop at mean >= {THRESHOLD}; "
        f"1 thread per process, one process at a time\n",
        flush=True,
    )
    rows = []
    for learner in args.learners:
        for seed in args.seeds:
            result = {"learner": learner, "seed": seed, **run_worker(__file__, learner, seed, args.max_steps)}
            rows.append(result)
            print(json.dumps(result), flush=True)
    print(
        "\n| learner | seed | env steps to -200 | startup s | train s | whole s | judged on 20 unseen starts |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        whole = None if row["train_s"] is None else row["startup_s"] + row["train_s"]
        print(
            f"| {NAMES[row['learner']]} | {row['seed']} | {fmt(row['steps_to'], 'd')} | {row['startup_s']:.1f} | "
            f"{fmt(row['train_s'], '.1f')} | {fmt(whole, '.1f')} | {row['judged']:.0f} |"
        )
    medians = {}
    print()
    for learner in args.learners:
        mine = [r for r in rows if r["learner"] == learner]
        reached = [r for r in mine if r["train_s"] is not None]
        whole = [r["startup_s"] + r["train_s"] for r in reached]
        medians[learner] = statistics.median(whole) if len(reached) == len(mine) else None
        print(
            f"{NAMES[learner]}: {len(reached)}/{len(mine)} reach -200; median "
            f"{fmt(statistics.median([r['steps_to'] for r in reached]) if reached else None, '.0f')} env steps, "
            f"{fmt(statistics.median(whole) if whole else None, '.1f')} s whole, "
            f"{fmt(statistics.median([r['train_s'] for r in reached]) if reached else None, '.1f')} s training; "
            f"judged {statistics.mean(r['judged'] for r in mine):.0f}"
        )
    peers = {k: v for k, v in medians.items() if k in ("sac", "ddpg") and v is not None}
    if peers:
        fastest = min(peers, key=peers.get)
        for learner in PRESETS:
            if medians.get(learner) is not None:
                print(
                    f"whole-process time ratio {learner} / fastest SB3 ({fastest}): "
                    f"{medians[learner] / peers[fastest]:.2f} (goal <= 0.25)"
                )


if __name__ == "__main__":
    main()
