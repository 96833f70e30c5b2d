"""Benchmark skeleton for issue 20 section 3: does a model of the system speed up learning? CACLA, the
natural actor-critic and the replay actor-critic with a model (Dyna, the model gradient, both) side by
side; prints a table of env steps and wall time to the goal.

    python scripts/bench_model.py [--envs pendulum dc_motor] [--learners ddpg ddpg_svg ...] [--seeds 0 1 2 3 4]
                                  [--steps N] [--override KEY=VALUE ...]

Every run trains once in its own single-threaded process with a checkpoint every ``CHUNK[env]`` env
steps (``--chunk`` overrides); each checkpoint's greedy policy is then judged on starts that neither
training nor the app's evaluation saw. Goals: Pendulum-v1 (``env=gym_pendulum``), judged mean return
>= -200 on 20 starts (judge seed 50,000, :func:`rltorch.training.judge.judge_policy`); the DC-motor
swing-up, 100 % of the 100 starts near hanging down of ``dc_motor_swing_up`` (the criterion of
``scripts/bench_dc_motor_actor_critic.py``). Reported per run: the env steps of the first checkpoint
at the goal, the wall time of the run when that checkpoint was written, the final judged value.

Learners (``--learners``): ``ddpg`` is ``experiment=pendulum_actor_critic_replay algo.tau=0.005`` (the
replay actor-critic with the DDPG loss, at the Polyak tau it had when these rows were measured); ``ddpg_dyna`` adds ``model=local_linear`` (half of every minibatch
imagined), ``ddpg_svg`` the model gradient alone (``model=local_linear model.dyna_ratio=0
algo.actor_gradient=model``), ``ddpg_svg_dyna`` both, ``ddpg_dyna_mlp`` Dyna with the MLP ensemble.
On the DC motor, ``cacla`` is ``experiment=dc_motor_actor_critic``, ``nac`` the natural actor-critic
on the same preset (untuned), ``nac_lstd`` the LSTD-Q(0.95) natural actor-critic on it (statistics never
forgotten, an actor step of 0.05 w whenever w turned by at most 1 degree over a batch; tuned on seeds
10-12) and ``cacla_svg`` that preset's actor moved along the model gradient
(``model=local_linear model.dyna_ratio=0 algo.actor_gradient=model``, untuned). The replay learners
there are the Pendulum-v1 preset on ``env=dc_motor_pendulum`` from random starts with gamma 0.98 (the
CACLA preset's), 16 copies, 64 env steps per batch, 0.25 updates per env step and rewards scaled by
0.01 (CACLA's scale), over ``REPLAY_BUDGET`` (307,200 env steps, judged every 51,200): settings set once
before any run and not tuned (seed 0 was the one run before the freeze).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scripts.worker import fmt, run_worker  # noqa: E402

JUDGE_EPISODES = {"pendulum": 20, "dc_motor": 100}
GOAL = {"pendulum": -200.0, "dc_motor": 1.0}
STEPS = {"pendulum": 30_000, "dc_motor": 4_000_000}
CHUNK = {"pendulum": 1_000, "dc_motor": 204_800}
REPLAY = {
    "ddpg": [],
    "ddpg_dyna": ["model=local_linear"],
    "ddpg_svg": ["model=local_linear", "model.dyna_ratio=0", "algo.actor_gradient=model"],
    "ddpg_svg_dyna": ["model=local_linear", "algo.actor_gradient=model"],
    "ddpg_dyna_mlp": ["model=mlp_ensemble"],
}
NAC_LSTD = [  # the LSTD-Q natural actor-critic on a fuzzy actor-critic preset (tuned on the DC motor, seeds 10-12)
    "algo=nac",
    "algo.natural_gradient=lstd",
    "algo.lstd_lambda=0.95",
    "algo.lstd_forget=1.0",
    "algo.angle_tolerance=1",
    "algo.actor_lr=0.05",
]
# the replay preset with the Polyak tau every published row of this benchmark was measured with
# (the preset's own tau is 0.03 since 2026-12-25)
REPLAY_BASE = ["experiment=pendulum_actor_critic_replay", "algo.tau=0.005"]
REPLAY_BUDGET = (307_200, 51_200)  # the replay learners' env steps and checkpoint interval on the DC motor
PRESETS = {
    **{("pendulum", name): [*REPLAY_BASE, *extra] for name, extra in REPLAY.items()},
    **{
        ("dc_motor", name): [
            *REPLAY_BASE,
            "env=dc_motor_pendulum",
            "+env.kwargs.random_start=true",
            "algo.gamma=0.98",
            "env.num_envs=16",
            "algo.frames_per_batch=64",
            "algo.updates_per_step=0.25",
            "algo.reward_scale=0.01",
            *extra,
        ]
        for name, extra in REPLAY.items()
    },
    ("dc_motor", "cacla"): ["experiment=dc_motor_actor_critic"],
    ("dc_motor", "nac"): ["experiment=dc_motor_actor_critic", "algo=nac", "algo.optimizer=adam"],
    ("dc_motor", "nac_lstd"): ["experiment=dc_motor_actor_critic", *NAC_LSTD],
    ("dc_motor", "cacla_svg"): [
        "experiment=dc_motor_actor_critic",
        "model=local_linear",
        "model.dyna_ratio=0",
        "algo.actor_gradient=model",
    ],
}
NAMES = {
    "ddpg": "replay actor-critic (DDPG)",
    "ddpg_dyna": "DDPG + Dyna (local linear)",
    "ddpg_svg": "DDPG + model gradient (local linear)",
    "ddpg_svg_dyna": "DDPG + Dyna + model gradient (local linear)",
    "ddpg_dyna_mlp": "DDPG + Dyna (MLP ensemble)",
    "cacla": "CACLA (online, dc_motor_actor_critic)",
    "nac": "natural actor-critic (online)",
    "nac_lstd": "LSTD-Q natural actor-critic (online)",
    "cacla_svg": "CACLA + model gradient (local linear, online)",
}


def judged(env: str, cfg, parts) -> float:
    """The judged mean return (pendulum) or swing-up success rate (DC motor) of the greedy policy."""
    if env == "pendulum":
        from rltorch.training.judge import judge_policy

        return judge_policy(cfg, parts, episodes=JUDGE_EPISODES[env])["return_mean"]
    import torch
    from tensordict import TensorDict

    from rltorch.planning.fuzzy import dc_motor_swing_up

    policy = parts.algorithm.eval_policy

    @torch.no_grad()
    def act(state: torch.Tensor) -> torch.Tensor:
        observation = TensorDict({"observation": state.to(torch.float32)}, batch_size=[state.shape[0]])
        return policy(observation).get("action").to(torch.float64)

    return dc_motor_swing_up(act, JUDGE_EPISODES[env]).success_rate


def worker(
    env: str, learner: str, seed: int, steps: int, chunk: int, out: Path, extra: tuple[str, ...] = ()
) -> dict:
    import torch

    from rltorch.training import checkpoint as ckpt
    from rltorch.training import compose_config, train
    from rltorch.training.parts import build_parts
    from rltorch.training.rundir import CHECKPOINT_DIR
    from rltorch.training.state import load_run_config, restore

    torch.set_num_threads(1)
    overrides = (
        PRESETS[(env, learner)]
        + list(extra)
        + [
            f"seed={seed}",
            f"train.total_steps={steps}",
            "logger=quiet",
            "eval.every=0",
            f"checkpoint.every={chunk}",
            f"checkpoint.keep={steps // chunk + 1}",
        ]
    )
    began = time.time()
    summary = train(compose_config(overrides), out)
    train_s = time.time() - began
    cfg = load_run_config(out)
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    history = []
    for path in ckpt.list_checkpoints(out / CHECKPOINT_DIR):
        restore(parts, ckpt.load_checkpoint(path), path, cfg)
        history.append(
            {
                "env_steps": int(path.stem.split("_")[-1]),
                "wall_s": os.path.getmtime(path) - began,
                "judged": judged(env, cfg, parts),
            }
        )
    hit = next((row for row in history if row["judged"] >= GOAL[env]), None)
    return {
        "steps_to": hit and hit["env_steps"],
        "wall_to": hit and hit["wall_s"],
        "final_judged": history[-1]["judged"] if history and not summary["diverged"] else float("nan"),
        "train_s": train_s,
        "history": history,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--envs", nargs="+", default=["pendulum"], choices=list(STEPS))
    parser.add_argument("--learners", nargs="+", default=list(REPLAY), choices=list(NAMES))
    parser.add_argument(
        "--steps",
        type=int,
        default=0,
        help="env steps per run (default: STEPS[env]; REPLAY_BUDGET for replay on the DC motor)",
    )
    parser.add_argument("--chunk", type=int, default=0, help="env steps between judged checkpoints")
    parser.add_argument(
        "--override", nargs="+", default=[], help="config overrides after every learner's preset (tuning)"
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--max-steps", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.worker:
        env, learner, chunk = args.worker.split(":")
        with tempfile.TemporaryDirectory() as tmp:
            result = worker(
                env, learner, args.seed, args.max_steps, int(chunk), Path(tmp) / "run", tuple(args.override)
            )
        args.result.write_text(json.dumps(result))
        return

    print(f"command: python {' '.join(sys.argv)}")
    print("judged at every checkpoint on unseen starts; 1 thread per process\n")
    rows = []
    for env in args.envs:
        for learner in args.learners:
            if (env, learner) not in PRESETS:
                continue
            budget = REPLAY_BUDGET if env == "dc_motor" and learner in REPLAY else (STEPS[env], CHUNK[env])
            steps, chunk = args.steps or budget[0], args.chunk or budget[1]
            for seed in args.seeds:
                extra = ("--override", *args.override) if args.override else ()
                result = run_worker(__file__, f"{env}:{learner}:{chunk}", seed, steps, extra)
                result.update(env=env, learner=learner, seed=seed, steps=steps)
                rows.append(result)
                print(json.dumps({k: v for k, v in result.items() if k != "history"}), flush=True)
    print(
        "\n| env | learner | seed | env steps run | env steps to goal | wall s to goal | final judged | train s |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        print(
            f"| {row['env']} | {NAMES[row['learner']]} | {row['seed']} | {row['steps']:,} | "
            f"{fmt(row['steps_to'], ',d')} | {fmt(row['wall_to'], '.0f')} | {row['final_judged']:.2f} | "
            f"{row['train_s']:.0f} |"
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
                f"{env}, {NAMES[learner]}: {len(reached)}/{len(mine)} reach the goal; median {fmt(median, '.0f')} env steps"
            )


if __name__ == "__main__":
    main()
