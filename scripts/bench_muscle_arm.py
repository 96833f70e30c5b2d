"""Benchmark: the actor-critics against the joint-space PID reference on env=muscle_arm (reach and hold).

    python scripts/bench_muscle_arm.py [--seeds 100 101 102 103 104] [--steps 200000] [--replay-steps 40000]
                                       [--only PRESET ...] [--quick] [--references-only] [--figure]

Every policy is judged on the same 100 targets that no training or evaluation saw: the first reset of a
100-copy ``env=muscle_arm`` seeded with ``JUDGE_SEED`` = 50,000 (training seeds its copies from the run's
seed, evaluations use eval.seed = 12,345, the PID gains were picked on seed 7). Each target is flown for
the episode's 5 s (100 steps) on the exact model (``env.dynamics``), the learners by their mean action.
Per policy: success (the end effector held within 2 cm for 1 s at some point of the episode), mean reach
time (successes only: the time success is first declared minus the 1 s hold, so within one step of
when that hold began), energy (the commanded pressures summed over the four muscles and the episode,
bar s), the mean final distance and the mean return. Learners (one run
per seed): ``experiment=muscle_arm_actor_critic`` (CACLA, MLP critic), ``muscle_arm_averaging_critic``
(CACLA, averaging-network critic), ``muscle_arm_actor_critic_replay`` (TD3) and
``muscle_arm_averaging_replay`` (TD3 with averaging prototype critics). References: the PID
(``rltorch.control.MuscleArmPID``, default gains, co-contraction 2.5 bar) and a uniformly random
pressure policy. Writes results/muscle_arm/bench_muscle_arm.md and .json (the presets of ``--only`` and
seeds other than the default in the name). One thread, one run at a time.
``--figure``: only the PID's reach of the first judged target, distance and pressures against time
(docs/img/muscle_arm_reach.png).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

JUDGE_SEED = 50_000
JUDGE_TARGETS = 100
OUT_DIR = ROOT / "results" / "muscle_arm"
SETTINGS = {
    "CACLA, MLP critic (muscle_arm_actor_critic)": "muscle_arm_actor_critic",
    "CACLA, averaging critic (muscle_arm_averaging_critic)": "muscle_arm_averaging_critic",
    "TD3 replay (muscle_arm_actor_critic_replay)": "muscle_arm_actor_critic_replay",
    "TD3, averaging prototype critics (muscle_arm_averaging_replay)": "muscle_arm_averaging_replay",
}


def judge_env():
    from rltorch.envs import make_env

    return make_env("muscle_arm", batch_size=JUDGE_TARGETS, seed=JUDGE_SEED)


@torch.no_grad()
def judge(policy: Callable[[torch.Tensor, object], torch.Tensor]) -> dict:
    """Flies ``policy(state, env) -> pressures [N, 4]`` from the judged starts to the judged targets."""
    env = judge_env()
    state = env.reset()["state"]
    n = state.shape[0]
    ever = torch.zeros(n, dtype=torch.bool)
    reach = torch.zeros(n)
    energy, total = torch.zeros(n), torch.zeros(n)
    for k in range(env.max_steps):
        action = policy(state, env).to(state.dtype).clamp(0.0, env.max_pressure)
        state, reward = env.dynamics(state, action)
        energy += action.sum(-1) * env.dt
        total += reward.squeeze(-1)
        now = env.success(state) & ~ever
        reach = torch.where(now, torch.tensor((k + 1 - env.hold_steps) * env.dt), reach)
        ever |= now
    return {
        "success": float(ever.float().mean()),
        "reach_time": float(reach[ever].mean()) if bool(ever.any()) else None,
        "energy": float(energy.mean()),
        "final_distance": float(env.end_effector_distance(state).mean()),
        "return": float(total.mean()),
    }


def pid_reference(batch: int = JUDGE_TARGETS) -> Callable:
    from rltorch.control import MuscleArmPID

    controller = None

    def policy(state: torch.Tensor, env) -> torch.Tensor:
        nonlocal controller
        if controller is None:
            controller = MuscleArmPID(env, batch_size=batch)
        return controller(state)

    return policy


def random_policy(seed: int = 0) -> Callable:
    generator = torch.Generator().manual_seed(seed)

    def policy(state: torch.Tensor, env) -> torch.Tensor:
        return env.max_pressure * torch.rand(state.shape[0], 4, generator=generator)

    return policy


def learned(algorithm) -> Callable:
    def policy(state: torch.Tensor, env) -> torch.Tensor:
        return algorithm.value_and_action(env.observation_from_state(state).float())[1]

    return policy


def train_run(preset: str, seed: int, steps: int, run_dir: Path) -> dict:
    from rltorch.training import compose_config, load_run, train

    cfg = compose_config(
        [
            f"experiment={preset}",
            f"seed={seed}",
            f"train.total_steps={steps}",
            f"algo.exploration.steps={steps}",
            "logger=quiet",
            "logger.video=false",
            "logger.histograms_every=0",
            "logger.surfaces_every=0",
            "logger.progress=false",
            f"checkpoint.every={steps}",
        ]
    )
    summary = train(cfg, run_dir)
    history = summary["eval_history"]
    return {
        "seed": seed,
        **judge(learned(load_run(run_dir)[1].algorithm)),
        "eval_return": [(int(e["env_steps"]), round(e["return_mean"], 1)) for e in history],
        "train_seconds": float(summary["train_wall_time_s"]),
    }


@torch.no_grad()
def reach(policy: Callable[[torch.Tensor, object], torch.Tensor], target: int = 0) -> dict[str, torch.Tensor]:
    """Judged target ``target`` flown by ``policy(state, env)`` for the episode on the exact model (all
    judged targets are flown, batched; this one is kept): ``times`` [T + 1] (s), ``elbow`` and
    ``end_effector`` [T + 1, 2] (m), ``distance`` [T + 1] (m) to ``target_position`` [2], the commands
    [T, 4] (bar, clipped to the box as in :func:`judge`) and the muscles' ``pressures`` [T, 4] after each
    step, and ``held`` [T] (bool: success declared by then)."""
    env = judge_env()
    state = env.reset()["state"]
    states, commands = [state[target]], []
    for _ in range(env.max_steps):
        action = policy(state, env).to(state.dtype).clamp(0.0, env.max_pressure)
        state = env.dynamics(state, action)[0]
        states.append(state[target])
        commands.append(action[target])
    states = torch.stack(states)
    elbow, end_effector = env.forward_kinematics(states[:, 0:2])
    return {
        "times": torch.arange(len(states), dtype=torch.float64) * env.dt,
        "elbow": elbow,
        "end_effector": end_effector,
        "target_position": states[0, 8:10],
        "distance": env.end_effector_distance(states),
        "commands": torch.stack(commands),
        "pressures": states[1:, 4:8],
        "held": env.success(states[1:]),
    }


@torch.no_grad()
def plot_reach(path: Path | None = None, target: int = 0):
    """The PID reference's reach of judged target ``target``: the end effector's distance to it and the
    four commanded and actual pressures against time (the co-contraction, the gravity load on the
    shoulder, the pressure lag); saved to ``path`` if given. Returns the figure."""
    import matplotlib.pyplot as plt

    env = judge_env()
    run = reach(pid_reference(), target)
    times, distances = run["times"].tolist(), run["distance"].tolist()
    commands, pressures = run["commands"], run["pressures"]
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 4.6), sharex=True)
    top.plot(times, [100 * d for d in distances], color="k")
    top.axhline(100 * env.tolerance, color="tab:green", linestyle="--", linewidth=0.8, label="tolerance 2 cm")
    top.set(ylabel="distance to target (cm)", yscale="log")
    top.legend(fontsize=7)
    for i, (name, colour) in enumerate(
        zip(MUSCLE_NAMES, ("tab:blue", "tab:orange", "tab:purple", "tab:red"), strict=True)
    ):
        bottom.step(times[1:], commands[:, i], where="pre", color=colour, linewidth=0.7, alpha=0.5)
        bottom.plot(times[1:], pressures[:, i], color=colour, label=name)
    bottom.set(xlabel="time (s)", ylabel="pressure (bar)")
    bottom.legend(fontsize=7, ncol=2)
    figure.suptitle(
        f"PID reference, judged target {target}: pressures (lines) and commands (steps)", fontsize=9
    )
    figure.tight_layout()
    if path is not None:
        figure.savefig(path, dpi=110)
    return figure


MUSCLE_NAMES = ("shoulder flexor", "shoulder extensor", "elbow flexor", "elbow extensor")


def table(rows: list[tuple[str, dict]]) -> str:
    lines = [
        "| policy | seed | success | reach time (s) | energy (bar s) | final distance (cm) | return | train s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, row in rows:
        reach = "-" if row["reach_time"] is None else f"{row['reach_time']:.2f}"
        lines.append(
            f"| {name} | {row.get('seed', '-')} | {100 * row['success']:.0f} % | {reach} | {row['energy']:.1f} | "
            f"{100 * row['final_distance']:.1f} | {row['return']:.1f} | {row.get('train_seconds', 0):.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    parser.add_argument("--steps", type=int, default=200_000, help="env steps per online (CACLA) run")
    parser.add_argument("--replay-steps", type=int, default=40_000, help="env steps per replay (TD3) run")
    parser.add_argument("--quick", action="store_true", help="one seed, 4,096 steps: the plumbing only")
    parser.add_argument("--references-only", action="store_true", help="only the PID and the random policy")
    parser.add_argument(
        "--only", nargs="+", choices=sorted(SETTINGS.values()), help="only these presets (and the references)"
    )
    parser.add_argument("--figure", action="store_true", help="only draw docs/img/muscle_arm_reach.png")
    args = parser.parse_args()
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        plot_reach(ROOT / "docs" / "img" / "muscle_arm_reach.png")
        return
    seeds = args.seeds[:1] if args.quick else args.seeds
    torch.set_num_threads(1)
    header = (
        f"command: python {' '.join(sys.argv)}\ntorch {torch.__version__}, 1 thread; judged on {JUDGE_TARGETS} "
        f"unseen targets (env seed {JUDGE_SEED}), 5 s each, on the exact model\n"
    )
    print(header, flush=True)
    rows = [
        ("PID reference (P_c = 2.5 bar)", judge(pid_reference())),
        ("random pressures", judge(random_policy())),
    ]
    for name, row in rows:
        print(json.dumps({"policy": name, **row}), flush=True)
    started = time.perf_counter()
    if not args.references_only:
        with tempfile.TemporaryDirectory() as tmp:
            for setting, preset in SETTINGS.items():
                if args.only and preset not in args.only:
                    continue
                steps = 4_096 if args.quick else args.replay_steps if "replay" in preset else args.steps
                for seed in seeds:
                    row = train_run(preset, seed, steps, Path(tmp) / f"{preset}-{seed}")
                    rows.append((setting, row))
                    print(json.dumps({"policy": setting, "steps": steps, **row}), flush=True)
    text = (
        f"{header}\n{table(rows)}\n\ntraining wall time {time.perf_counter() - started:.0f} s; env steps per run: "
        f"{args.steps:,} (CACLA), {args.replay_steps:,} (TD3)\n"
    )
    print(text)
    if not args.quick and not args.references_only:
        OUT_DIR.mkdir(parents=True, exist_ok=True)
        stem = "bench_muscle_arm" + "".join(f"-{preset}" for preset in args.only or ())
        if args.seeds != parser.get_default("seeds"):
            stem += "-seeds-" + "-".join(str(seed) for seed in seeds)  # a run on other seeds keeps the first
        (OUT_DIR / f"{stem}.md").write_text(text)
        (OUT_DIR / f"{stem}.json").write_text(json.dumps([{"policy": n, **r} for n, r in rows]))


if __name__ == "__main__":
    main()
