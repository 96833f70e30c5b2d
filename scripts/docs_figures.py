"""The documentation's pictures: small PNGs in docs/img/, one function per figure, fast settings.

    python scripts/docs_figures.py                        # every figure (about 3 minutes on 2 cores)
    python scripts/docs_figures.py --only maze,cascade    # some of them
    python scripts/docs_figures.py --out /tmp/img         # elsewhere

Figures (``--only`` names): ``maze`` (deck 001's empty-maze error against the discount, its
convergence at gamma = 1, and V* of the wall maze; rltorch.lectures), ``pendulum`` (the main job,
3 seeds of 20,000 env steps: the learning curve and seed 0's value / policy surface, the
``surfaces/value_policy`` image TensorBoard shows), ``bench_learning`` (the learning curve of
``experiment=gym_pendulum_mlp``, the first row of the Q-learning benchmark), ``cascade`` (the cart-pole cascade's response to
a 0.5 m step after a short ``experiment=cartpole_cascade`` run), ``fetch`` (a frame of each Fetch
task, rendered by MuJoCo offscreen: ``MUJOCO_GL=egl``). Every figure prints the settings it ran with;
the numbers on the doc pages come from the commands named there, not from these short runs.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

DPI = 80  # small files: every PNG stays well under 150 KB


def save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    print(f"  wrote {path} ({path.stat().st_size / 1024:.0f} KB)")


# -- the figures ----------------------------------------------------------------------------------
def maze(out: Path) -> None:
    """Deck 001's maze: error vs discount (21 discounts), convergence at gamma = 1 (3,200
    iterations), V* of the wall maze; float64 as in the lectures' tables."""
    from rltorch import lectures
    from rltorch.planning import q_iteration

    dtype = torch.float64
    gammas = torch.linspace(0, 1, 21, dtype=dtype)
    sweep = lectures.maze_discount_sweep(gammas, dtype=dtype)
    convergence = lectures.maze_convergence(1.0, iterations=3200, record_every=50, dtype=dtype)
    wall = lectures.maze_problem("wall")
    v_star = q_iteration(wall.mdp, 1.0, dtype=dtype).values
    cells = wall.cells.long()
    size = int(cells.max()) + 1
    image = np.full((size, size), np.nan)
    image[cells[:, 1].numpy(), cells[:, 0].numpy()] = v_star.reshape(-1).numpy()

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    for update in ("averaging", "standard"):
        axes[0].semilogy(gammas, sweep[update]["mae"].clamp_min(1e-8), marker="o", ms=3, label=f"{update} DP")
        its, errs = convergence[update]
        axes[1].semilogy(its, errs.clamp_min(1e-16), label=f"{update} DP")
    axes[0].set(xlabel="discount factor", ylabel="mean |V - V*|", title="Empty maze: error vs discount")
    axes[1].set(xlabel="iterations", ylabel="mean |V - V*|", title="Empty maze: convergence, gamma = 1")
    for ax in axes[:2]:
        ax.legend()
        ax.grid(alpha=0.3)
    shown = axes[2].imshow(image, origin="lower", cmap="viridis")
    axes[2].set(xlabel="x", ylabel="y", title="Wall maze: V* (gamma = 1)")
    fig.colorbar(shown, ax=axes[2])
    save(fig, out / "maze.png")


def pendulum(out: Path) -> None:
    """The main job (scripts/train.py's default config) on 3 seeds, 20,000 env steps each: the
    evaluation return against env steps, and seed 0's value / policy surface."""
    from rltorch.plots import learning_curve_figure
    from rltorch.training import compose_config, load_run, surface_figure, train

    steps, seeds = 20_000, (0, 1, 2)
    curves = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            overrides = [f"seed={seed}", f"train.total_steps={steps}", "eval.every=1000", "logger=quiet"]
            print("  train.py", " ".join(overrides))
            run_dir = Path(tmp) / f"seed{seed}"
            summary = train(compose_config(overrides), run_dir)
            history = summary["eval_history"]
            curves[f"seed {seed}"] = ([h["env_steps"] for h in history], [h["return_mean"] for h in history])
            if seed == seeds[0]:
                _, parts = load_run(run_dir)
                fig = surface_figure(parts, title=f"pendulum, MLP Q-learning, after {steps:,} env steps")
                save(fig, out / "value_policy_surface.png")
    fig = learning_curve_figure(curves, ylabel="eval/return_mean")
    fig.axes[0].axhline(-200, color="k", ls=":", lw=1)
    fig.axes[0].set_title("python scripts/train.py (pendulum, MLP Q-learning with replay)")
    save(fig, out / "learning_curve.png")


def bench_learning(out: Path) -> None:
    """``experiment=gym_pendulum_mlp`` (the first row of scripts/bench_learning.py's table) on 3 seeds
    of 20,000 env steps, evaluated as the bench does (every 1,000 env steps, 10 episodes)."""
    from rltorch.plots import learning_curve_figure
    from rltorch.training import compose_config, train

    curves = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (0, 1, 2):
            overrides = [
                "experiment=gym_pendulum_mlp",
                f"seed={seed}",
                "train.total_steps=20000",
                "eval.every=1000",
                "eval.episodes=10",
                "logger=quiet",
            ]
            print("  train.py", " ".join(overrides))
            history = train(compose_config(overrides), Path(tmp) / f"seed{seed}")["eval_history"]
            curves[f"seed {seed}"] = ([h["env_steps"] for h in history], [h["return_mean"] for h in history])
    fig = learning_curve_figure(curves, ylabel="eval/return_mean")
    fig.axes[0].axhline(-200, color="k", ls=":", lw=1)
    fig.axes[0].set_title("experiment=gym_pendulum_mlp (gymnasium Pendulum-v1)")
    save(fig, out / "bench_learning_curve.png")


def cascade(out: Path) -> None:
    """``experiment=cartpole_cascade`` for 200,000 env steps (the bench's seeds first track the step
    at 98,304), then the closed loop's response to a 0.5 m step of the position reference."""
    from rltorch.envs.response import STEP, step_metrics, step_response
    from rltorch.training import compose_config, load_run, train

    overrides = ["experiment=cartpole_cascade", "train.total_steps=200000", "logger=quiet", "eval.every=0"]
    print("  train.py", " ".join(overrides))
    with tempfile.TemporaryDirectory() as tmp:
        train(compose_config(overrides), Path(tmp) / "run")
        cfg, parts = load_run(Path(tmp) / "run")
    response = step_response(cfg, parts.algorithm.eval_policy)
    metrics = step_metrics(response["t"], response["x"], response["theta"])
    print(
        f"  step response: rise {metrics['rise_time_s']:.2f} s, overshoot {metrics['overshoot_pct']:.1f} %, "
        f"max |theta| {metrics['max_abs_theta_rad']:.3f} rad"
    )
    fig, axes = plt.subplots(3, 1, figsize=(6.5, 5), sharex=True, constrained_layout=True)
    t = response["t"]
    axes[0].plot(t, response["x_ref"], "k--", lw=1, label="x_ref")
    axes[0].plot(t, response["x"], "C0", label="x")
    axes[1].plot(t, response["theta_ref"], "k--", lw=1, label="theta_ref")
    axes[1].plot(t, response["theta"], "C1", label="theta")
    axes[2].plot(t, response["force"], "C2", lw=0.8)
    axes[0].set_ylabel("cart position [m]")
    axes[1].set_ylabel("pole angle [rad]")
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    for ax in axes[:2]:
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Cascade: learned inner loop, {STEP} m step (200k env steps of training)", fontsize=10)
    save(fig, out / "cascade_step_response.png")


def fetch(out: Path) -> None:
    """The first frame of each Fetch task (seed 0), rendered offscreen by MuJoCo."""
    from rltorch.envs import FetchEnv

    tasks = ("fetch_reach", "fetch_push", "fetch_pick_and_place", "fetch_slide")
    frames = []
    for task in tasks:
        env = FetchEnv(task, batch_size=(1,), seed=0, render_size=200)
        try:
            env.reset()
            frames.append(env.render_frames()[0])
        finally:
            env.close()
    fig, axes = plt.subplots(1, len(tasks), figsize=(2.5 * len(tasks), 2.75), constrained_layout=True)
    for ax, task, frame in zip(axes, tasks, frames, strict=True):
        ax.imshow(frame)
        ax.set_title(task, fontsize=9)
        ax.axis("off")
    save(fig, out / "fetch_tasks.png")


FIGURES = {
    "maze": maze,
    "pendulum": pendulum,
    "bench_learning": bench_learning,
    "cascade": cascade,
    "fetch": fetch,
}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default=str(ROOT / "docs" / "img"), help="output directory")
    parser.add_argument("--only", default=",".join(FIGURES), help=f"comma-separated, of {list(FIGURES)}")
    args = parser.parse_args(argv)
    names = [name for name in args.only.split(",") if name]
    unknown = sorted(set(names) - set(FIGURES))
    if unknown:
        parser.error(f"unknown figures {unknown}; known: {list(FIGURES)}")
    print("command:", shlex.join([sys.executable, *sys.argv]))
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        started = time.perf_counter()
        print(f"{name}:")
        FIGURES[name](out)
        print(f"  {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
