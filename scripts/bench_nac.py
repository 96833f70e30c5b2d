"""Benchmark: the natural actor-critic (``algo=nac``) against the vanilla online actor-critic
(``algo=actor_critic``, the deck's rule) on the scalar LQR and the batched torch pendulum; prints a table.

    python scripts/bench_nac.py [--seeds 10 11 12] [--envs lqr pendulum] [--learners nac nac_plain actor_critic]

Every run trains once in its own single-threaded process with a checkpoint every ``CHUNK[env]`` env
steps; each checkpoint's greedy policy is then judged on 20 start states that neither training nor
the app's evaluation saw (the env seeded with 50,000, :func:`rltorch.training.judge.judge_policy`).
Reported: the env steps of the first checkpoint whose judged mean return reaches the threshold, the
final judged return, and the gain of a linear LQR policy. Thresholds: LQR, the return of the exact
discounted Riccati gain K on the same 20 starts times 1.01 (1 % more cost than the optimum); pendulum,
-200. Seeds 10-12 were fixed before any tuning (the rates below were chosen on seed 0).

LQR (x' = x + u, cost x^2 + u^2, gamma 0.9, 64 copies, sigma = 0.5): actor a 3-core odd fuzzy partition
of [-4, 4] (h = c x exactly there, so k = -c), critic V 9 fuzzy cores, V and w by plain SGD.
Pendulum (``--envs pendulum``, not in the default run): the preset ``experiment=pendulum_actor_critic``
(15 x 15 fuzzy actor and critic, 1024 copies, sigma 0.5 of the half-range) with each learner's rule.
In tuning on seed 0 the natural actor-critic did not learn there (judged -1,200 to -1,260 after
300k steps with actor_lr 0.01 to 10; 256 copies with actor_lr 1, advantage_lr 0.5 diverged): with
|u| <= 2 and sigma = 1 most explored actions are clipped, and psi is the score of the unclipped
Gaussian. ``nac_lstd`` on the pendulum is the LSTD-Q form with the DC motor's settings
(scripts/bench_model.py), ``cacla`` the preset itself.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scripts.bench_model import NAC_LSTD  # noqa: E402
from scripts.worker import fmt, run_worker  # noqa: E402

GAMMA = 0.9
JUDGE_EPISODES = 20
LQR_BASE = [
    "env=lqr",
    "env.num_envs=64",
    "actor=fuzzy",
    "actor.num_points=[3]",
    "approximator=fuzzy",
    "approximator.num_points=[9]",
    f"algo.gamma={GAMMA}",
    "algo.reward_scale=1",
    "algo.frames_per_batch=64",
    "algo.actor_odd=true",
    "algo.exploration.start=0.05",
    "eval.every=0",
]
PRESETS = {
    ("lqr", "nac"): [
        *LQR_BASE,
        "algo=nac",
        "algo.critic_lr=0.5",
        "algo.advantage_lr=0.7",
        "algo.actor_lr=0.02",
    ],
    ("lqr", "nac_plain"): [
        *LQR_BASE,
        "algo=nac",
        "algo.critic_features=plain",
        "algo.critic_lr=0.5",
        "algo.advantage_lr=0.5",
        "algo.actor_lr=0.02",
    ],
    ("lqr", "nac_episodic"): [
        *LQR_BASE,
        "algo=nac",
        "algo.natural_gradient=episodic",
        "algo.episodes_per_update=64",
        "algo.episodic_baseline=critic",
        "algo.critic_lr=0.5",
        "algo.actor_lr=0.2",
    ],
    ("lqr", "nac_lstd"): [
        *LQR_BASE,
        "algo=nac",
        "algo.natural_gradient=lstd",
        "algo.lstd_forget=0.5",
        "algo.actor_lr=0.1",
    ],
    ("lqr", "actor_critic"): [
        *LQR_BASE,
        "algo=actor_critic",
        "algo.optimizer=sgd",
        "algo.grad_clip=null",
        "algo.critic_lr=0.5",
        "algo.actor_lr=0.6",
    ],
    ("pendulum", "nac"): [
        "experiment=pendulum_actor_critic",
        "algo=nac",
        "algo.critic_lr=0.1",
        "algo.advantage_lr=0.5",
        "algo.actor_lr=1.0",
        "algo.exploration.start=0.5",
        "eval.every=0",
    ],
    ("pendulum", "nac_lstd"): ["experiment=pendulum_actor_critic", *NAC_LSTD, "eval.every=0"],
    ("pendulum", "cacla"): ["experiment=pendulum_actor_critic", "eval.every=0"],
    ("pendulum", "actor_critic"): [
        "experiment=pendulum_actor_critic",
        "algo=actor_critic",
        "algo.actor_rule=deck",
        "eval.every=0",
    ],
}
STEPS = {"lqr": 40_960, "pendulum": 1_024_000}
CHUNK = {"lqr": 2_048, "pendulum": 51_200}
NAMES = {
    "nac": "NAC, compatible critic (algo=nac)",
    "nac_plain": "NAC, plain critic (algo=nac critic_features=plain)",
    "nac_episodic": "episodic NAC (algo=nac natural_gradient=episodic)",
    "nac_lstd": "LSTD-Q NAC (algo=nac natural_gradient=lstd)",
    "actor_critic": "vanilla actor-critic (algo=actor_critic, deck rule)",
    "cacla": "CACLA (experiment=pendulum_actor_critic)",
}


def riccati_return(cfg, parts) -> float:
    """The judged mean return of u = -K x (K the discounted Riccati gain) on the judge's starts."""
    from types import SimpleNamespace

    import torch
    from tensordict.nn import TensorDictModule
    from torch import nn

    from rltorch.envs.lqr import ScalarLQREnv
    from rltorch.training.judge import judge_policy

    _, gain = ScalarLQREnv(1, **dict(cfg.env.kwargs or {})).model.riccati(GAMMA)

    class Gain(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return -gain * x

    policy = TensorDictModule(Gain(), ["observation"], ["action"])
    fake = SimpleNamespace(algorithm=SimpleNamespace(eval_policy=policy), info=parts.info)
    return judge_policy(cfg, fake, episodes=JUDGE_EPISODES)["return_mean"]


def lqr_gain(parts) -> float:
    """k of the greedy policy h(x) = -k x, read at x = 1."""
    import torch

    with torch.no_grad():
        return -float(parts.algorithm.eval_policy(_observation(torch.ones(1, 1)))["action"])


def _observation(x):
    from tensordict import TensorDict

    return TensorDict({"observation": x}, batch_size=[x.shape[0]])


def worker(env: str, learner: str, seed: int, out: Path) -> dict:
    import torch

    from rltorch.errors import ConfigError
    from rltorch.training import checkpoint as ckpt
    from rltorch.training import compose_config, train
    from rltorch.training.judge import judge_policy
    from rltorch.training.parts import build_parts
    from rltorch.training.rundir import CHECKPOINT_DIR
    from rltorch.training.state import load_run_config, restore

    torch.set_num_threads(1)
    steps = STEPS[env]
    overrides = PRESETS[(env, learner)] + [
        f"seed={seed}",
        f"train.total_steps={steps}",
        "logger=quiet",
        f"checkpoint.every={CHUNK[env]}",
        f"checkpoint.keep={steps // CHUNK[env] + 1}",
    ]
    began = time.perf_counter()
    try:
        summary = train(compose_config(overrides), out)
    except ConfigError as error:  # the collector refuses a non-finite action: the policy blew up
        if "must be finite" not in str(error):
            raise
        summary = {"diverged": True}
    train_s = time.perf_counter() - began
    cfg = load_run_config(out)
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    threshold = riccati_return(cfg, parts) * 1.01 if env == "lqr" else -200.0
    history = []
    for path in ckpt.list_checkpoints(out / CHECKPOINT_DIR):
        restore(parts, ckpt.load_checkpoint(path), path, cfg)
        judged = judge_policy(cfg, parts, episodes=JUDGE_EPISODES)["return_mean"]
        row = {"env_steps": int(path.stem.split("_")[-1]), "judged": judged}
        if env == "lqr":
            row["gain"] = lqr_gain(parts)
        history.append(row)
    hit = next((row for row in history if row["judged"] >= threshold), None)
    last = history[-1] if history and not summary["diverged"] else {"judged": float("nan")}
    return {
        "threshold": threshold,
        "steps_to": hit and hit["env_steps"],
        "final_judged": last["judged"],
        "final_gain": last.get("gain"),
        "train_s": train_s,
        "diverged": bool(summary["diverged"]),
        "history": history,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[10, 11, 12])
    parser.add_argument("--envs", nargs="+", default=["lqr"], choices=list(STEPS))
    parser.add_argument(
        "--learners", nargs="+", default=["nac", "nac_plain", "actor_critic"], choices=list(NAMES)
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--max-steps", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    from rltorch.envs.lqr import ScalarLQR

    if args.worker:
        env, learner = args.worker.split(":")
        with tempfile.TemporaryDirectory() as tmp:
            result = worker(env, learner, args.seed, Path(tmp) / "run")
        args.result.write_text(json.dumps(result))
        return

    print(f"command: python {' '.join(sys.argv)}")
    print(
        f"judged on {JUDGE_EPISODES} unseen starts (judge seed 50,000) at every checkpoint; 1 thread per process\n"
    )
    rows = []
    for env in args.envs:
        _, exact = ScalarLQR(1.0, 1.0, 1.0, 1.0).riccati(GAMMA)
        for learner in args.learners:
            if (env, learner) not in PRESETS:
                continue
            for seed in args.seeds:
                result = run_worker(__file__, f"{env}:{learner}", seed, 0)
                result.update(env=env, learner=learner, seed=seed)
                rows.append(result)
                brief = {k: v for k, v in result.items() if k != "history"}
                print(json.dumps(brief), flush=True)
        if env == "lqr":
            print(f"LQR: exact discounted Riccati gain K = {exact:.4f}")
    print(
        "\n| env | learner | seed | threshold | env steps to threshold | final judged | final gain k | train s |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        print(
            f"| {row['env']} | {NAMES[row['learner']]} | {row['seed']} | {row['threshold']:.2f} | "
            f"{fmt(row['steps_to'], 'd')} | {row['final_judged']:.2f} | {fmt(row['final_gain'], '.3f')} | "
            f"{row['train_s']:.1f} |"
        )
    print()
    for env in args.envs:
        for learner in args.learners:
            mine = [r for r in rows if r["env"] == env and r["learner"] == learner]
            if not mine:
                continue
            reached = [r["steps_to"] for r in mine if r["steps_to"] is not None]
            median = statistics.median(reached) if len(reached) == len(mine) else None
            print(
                f"{env}, {NAMES[learner]}: {len(reached)}/{len(mine)} reach; median {fmt(median, '.0f')} env steps"
            )


if __name__ == "__main__":
    main()
