"""Deck 000 slides 54-56: the actor-critic as the inner loop of a cascade for the cart-pole.

Trains ``experiment=cartpole_cascade`` (the outer PID position loop is part of the env, the online
fuzzy CACLA learns the inner angle loop) or loads a run directory (``--run``), then writes to
``--out`` (default results/cascade/):

- ``critic_surface.png`` / ``actor_surface.png``: V(e, theta_dot) and h(e, theta_dot) over the
  angle error and the angular velocity (slide 55), and ``surfaces.png`` (both as heat maps,
  ``rltorch.training.surface_figure``);
- ``trajectory_while_learning.png``: cart position and its reference, pole angle and its
  reference, and force against time, one evaluation episode (env copy 0 of the evaluation env,
  the same start and references every time) with the controller of each kept checkpoint, laid
  end to end (slide 56);
- ``step_response.png``: the learned controller's closed loop for a 0.5 m step of the position
  reference at t = 0 from rest (cart position, reference, pole angle, force), with its rise time
  (10-90 %), overshoot, 2 % settling time and the largest |theta|, which are also printed.

    python scripts/demo_cascade.py                       # train (about 10 s) and plot
    python scripts/demo_cascade.py --run runs/<date>/<time>
    python scripts/demo_cascade.py seed=1 train.total_steps=500000   # Hydra overrides of the preset
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402

from rltorch.envs.build import build_env  # noqa: E402
from rltorch.envs.response import STEP, step_metrics, step_response, trace  # noqa: E402
from rltorch.plots import state_grid  # noqa: E402
from rltorch.training import checkpoint as ckpt  # noqa: E402
from rltorch.training import compose_config, load_run_config, surface_figure, train  # noqa: E402
from rltorch.training.parts import build_parts  # noqa: E402
from rltorch.training.rundir import CHECKPOINT_DIR  # noqa: E402
from rltorch.training.state import restore  # noqa: E402

SNAPSHOTS = 5  # checkpoints shown in the trajectory while learning (the untrained one included)


def parse_args(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run", help="a finished run directory to load instead of training")
    parser.add_argument("--out", default="results/cascade", help="output directory of the PNGs")
    parser.add_argument("--run-dir", default=None, help="where to train (default runs/cascade-demo/<time>)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of experiment=cartpole_cascade")
    return parser.parse_args(argv)


# -- pieces -------------------------------------------------------------------------------------
def parts_at(cfg, path: Path | None):
    """The run's parts restored from checkpoint ``path`` (None: freshly built, untrained)."""
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    if path is not None:
        restore(parts, ckpt.load_checkpoint(path), path, cfg)
    return parts


@torch.no_grad()
def episode(cfg, policy, *, seed: int) -> dict[str, np.ndarray]:
    """One greedy episode of a one-copy env seeded ``seed``: t, x, x_ref, theta, theta_ref, force."""
    env = build_env(cfg.env, num_envs=1, seed=seed, discrete=False, algorithm=cfg.algo.name)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.base_env.max_steps, policy, break_when_any_done=True)
    return trace(rollout[0], env.base_env.tau)


# -- figures ------------------------------------------------------------------------------------
def surfaces(parts, out: Path, title: str) -> None:
    space = parts.info.state
    axis0, axis1, states = state_grid(space.low, space.high, 41)
    with torch.no_grad():
        value, action = parts.algorithm.value_and_action(space.to_observation(states))
    grid0, grid1 = np.meshgrid(axis0.numpy(), axis1.numpy())
    for name, data, label in (
        ("critic", value.numpy(), "V(e, theta_dot) (critic, reward x reward_scale)"),
        ("actor", action[..., 0].numpy(), "h(e, theta_dot) (actor, force in N)"),
    ):
        fig = plt.figure(figsize=(5.5, 4.5))
        ax = fig.add_subplot(projection="3d")
        ax.plot_surface(grid0, grid1, data, cmap="viridis" if name == "critic" else "coolwarm")
        ax.set_xlabel(f"{space.names[0]} e [rad]")
        ax.set_ylabel(f"{space.names[1]} [rad/s]")
        ax.set_title(f"{name.capitalize()} surface, {title}", fontsize=9)
        ax.set_zlabel(label.split(" (")[0])
        fig.tight_layout()
        fig.savefig(out / f"{name}_surface.png", dpi=120)
        plt.close(fig)
    fig = surface_figure(parts, title=f"cartpole_cascade, {title}")
    if fig is not None:
        fig.savefig(out / "surfaces.png", dpi=120)
        plt.close(fig)


def signals_figure(segments: list[tuple[str, dict]], path: Path, title: str) -> None:
    """x and x_ref, theta and theta_ref, force against time; segments laid end to end."""
    fig, axes = plt.subplots(3, 1, figsize=(11 if len(segments) > 1 else 7, 7), sharex=True)
    offset = 0.0
    for index, (label, sig) in enumerate(segments):
        t = sig["t"] + offset
        first = index == 0
        axes[0].plot(t, sig["x_ref"], "k--", lw=1, label="x_ref" if first else None)
        axes[0].plot(t, sig["x"], "C0", label="x" if first else None)
        axes[1].plot(t, sig["theta_ref"], "k--", lw=1, label="theta_ref" if first else None)
        axes[1].plot(t, sig["theta"], "C1", label="theta" if first else None)
        axes[2].plot(t, sig["force"], "C2", lw=0.8)
        if len(segments) > 1:
            for ax in axes:
                ax.axvline(offset, color="0.6", lw=0.8)
            end = " (fell)" if sig["terminated"] else ""
            height = 0.92 - 0.09 * (index % 3)  # staggered: short (fallen) episodes sit close together
            axes[0].text(
                offset + 0.3, height, label + end, transform=axes[0].get_xaxis_transform(), fontsize=8
            )
        offset = float(t[-1]) + 0.02
    axes[0].set_ylabel("cart position [m]")
    axes[1].set_ylabel("pole angle [rad]")
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("time [s]")
    for ax in axes[:2]:
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def pick(paths: list[Path], count: int) -> list[Path]:
    """``count`` checkpoints spread over the list, the newest included."""
    if len(paths) <= count:
        return paths
    index = np.unique(np.round(np.geomspace(1, len(paths), count)).astype(int) - 1)
    return [paths[i] for i in index]


def main(argv=None) -> dict:
    args = parse_args(argv)
    print("command:", shlex.join([sys.executable, *sys.argv]))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.run:
        run_dir = Path(args.run)
        cfg = load_run_config(run_dir)
        summary_path = run_dir / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    else:
        overrides = [
            "experiment=cartpole_cascade",
            "logger=quiet",
            # keep every checkpoint, so the trajectory while learning can replay them
            "checkpoint.every=51200",
            "checkpoint.keep=1000",
            *args.overrides,
        ]
        cfg = compose_config(overrides)
        run_dir = Path(args.run_dir or f"runs/cascade-demo/{time.strftime('%Y-%m-%d_%H-%M-%S')}")
        print("training:", " ".join(overrides), "->", run_dir)
        summary = train(cfg, run_dir)
    if summary is not None:
        history = [(h["env_steps"], round(h["return_mean"], 2)) for h in summary["eval_history"]]
        print(
            f"training: {summary['env_steps']} env steps, {summary['train_wall_time_s']:.1f} s of training "
            f"({summary['wall_time_s']:.1f} s with evaluation); eval return "
            f"{summary['eval']['return_mean']:.2f} +- {summary['eval']['return_std']:.2f} over "
            f"{summary['eval']['episodes']} episodes"
        )
        print("eval history (env steps, mean return):", history)
    paths = ckpt.list_checkpoints(run_dir / CHECKPOINT_DIR)
    if not paths:
        raise SystemExit(f"{run_dir} holds no checkpoint")
    final = parts_at(cfg, paths[-1])
    steps_final = int(ckpt.load_checkpoint(paths[-1])["counters"]["env_steps"])

    surfaces(final, out, f"after {steps_final} steps")

    segments = []
    for path in [None, *pick(paths, SNAPSHOTS - 1)]:
        parts = parts_at(cfg, path)
        steps = 0 if path is None else int(ckpt.load_checkpoint(path)["counters"]["env_steps"])
        sig = episode(cfg, parts.algorithm.eval_policy, seed=int(cfg.eval.seed))
        segments.append((f"{steps} steps", sig))
        print(
            f"trajectory while learning: after {steps:>8d} env steps: return {sig['reward'].sum():8.2f}, "
            f"{len(sig['t'])} steps{' (fell)' if sig['terminated'] else ''}"
        )
    signals_figure(
        segments, out / "trajectory_while_learning.png", "Trajectory while learning (evaluation episodes)"
    )

    response = step_response(cfg, final.algorithm.eval_policy)
    metrics = step_metrics(response["t"], response["x"], response["theta"])
    signals_figure(
        [("step", response)],
        out / "step_response.png",
        f"Learned inner loop: {STEP} m step of the position reference",
    )
    settle = {
        band: f"{value:.2f} s"
        if math.isfinite(value)
        else f"not within {band} by {metrics['duration_s']:.0f} s"
        for band, value in (("2%", metrics["settling_time_2pct_s"]), ("5%", metrics["settling_time_5pct_s"]))
    }
    print(
        f"step response ({STEP} m): rise time {metrics['rise_time_s']:.2f} s, overshoot "
        f"{metrics['overshoot_pct']:.1f} %, 2% settling time {settle['2%']} (5%: {settle['5%']}), "
        f"max |theta| {metrics['max_abs_theta_rad']:.3f} rad, initial undershoot {metrics['undershoot_m']:.3f} m, "
        f"x at {metrics['duration_s']:.1f} s = {metrics['final_x_m']:.3f} m"
    )
    print("figures:", ", ".join(sorted(p.name for p in out.glob("*.png"))), "in", out)
    return {"metrics": metrics, "summary": summary, "run_dir": str(run_dir)}


if __name__ == "__main__":
    main()
