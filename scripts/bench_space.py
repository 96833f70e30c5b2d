"""Benchmark: averaging Q-learning with the averaging (prototype) network vs the standard MLP on env=space.

    python scripts/bench_space.py [--seeds 0 1] [--steps 40000] [--quick] [--references-only]

Every policy is judged on the same 100 start-goal pairs that no training or evaluation saw: the first
reset of a 100-copy ``env=space`` (three_planets layout) seeded with ``JUDGE_SEED`` = 50,000
(training seeds its copies from the run's seed, evaluations use eval.seed = 12,345; both fixed before
any tuning). Each pair is flown greedily on the exact model (``env.dynamics``) until it terminates or
400 steps pass. Per policy: success (goal reached, no crash), crash rate (inside a planet), off-map
rate, timeouts, mean fuel used (sum of thrust x dt, the delta-v), and mean time to goal (time units,
successes only). Learners: ``experiment=space_averaging`` and ``experiment=space_mlp``, one run per
seed. References that need no learning: ``straight line`` (fly the segment to the goal at a set speed,
gravity cancelled: the layout puts a planet on it) and ``potential field`` (the same with the layout's
planets repelling: a model-based heuristic, not an optimal plan), the latter also snapped to the
Q-learners' 9-action grid. Writes results/space/bench_space.md.
One thread, one run at a time, in this process.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

JUDGE_SEED = 50_000
JUDGE_PAIRS = 100
OUT_DIR = ROOT / "results" / "space"
SETTINGS = {
    "averaging network (experiment=space_averaging)": ["experiment=space_averaging"],
    "standard MLP (experiment=space_mlp)": ["experiment=space_mlp"],
}


def judge_env():
    from rltorch.envs import make_env

    return make_env("space", batch_size=JUDGE_PAIRS, seed=JUDGE_SEED)


@torch.no_grad()
def judge(policy: Callable[[torch.Tensor, object], torch.Tensor]) -> dict:
    """Flies ``policy(state, env) -> action [N, 2]`` from the judged pairs on ``env.dynamics``."""
    env = judge_env()
    state = env.reset()["state"]
    n = state.shape[0]
    alive = torch.ones(n, dtype=torch.bool)
    outcome = torch.full((n,), 3)  # 0 success, 1 crash, 2 off the map, 3 timeout
    fuel = torch.zeros(n)
    steps = torch.zeros(n)
    for _ in range(env.max_steps):
        action = policy(state, env).to(state.dtype)
        action = torch.maximum(torch.minimum(action, env.action_high), env.action_low)
        next_state, _ = env.dynamics(state, action)
        fuel += torch.where(alive, action[:, 0] * env.dt, 0.0)
        steps += alive.float()
        for code, hit in (
            (0, env.success(next_state)),
            (1, env.crashed(next_state)),
            (2, env.left_map(next_state)),
        ):
            outcome = torch.where(alive & hit & (outcome == 3), torch.full_like(outcome, code), outcome)
        alive &= ~env.is_terminal(next_state).squeeze(-1)
        state = torch.where(alive.unsqueeze(-1), next_state, state)
        if not bool(alive.any()):
            break
    success = outcome == 0
    return {
        "success": float(success.float().mean()),
        "crash": float((outcome == 1).float().mean()),
        "off_map": float((outcome == 2).float().mean()),
        "timeout": float((outcome == 3).float().mean()),
        "fuel": float(fuel.mean()),
        "time_to_goal": float((steps[success] * env.dt).mean()) if bool(success.any()) else None,
    }


def steer(desired: torch.Tensor, state: torch.Tensor, env) -> torch.Tensor:
    """Turn toward the desired acceleration's direction (gain 4, clipped to max_turn); thrust |desired|
    (clipped) once the heading is within 0.5 rad of it."""
    angle = torch.atan2(desired[:, 1], desired[:, 0])
    error = torch.remainder(angle - state[:, 4] + math.pi, 2 * math.pi) - math.pi
    turn = (4.0 * error).clamp(-env.max_turn, env.max_turn)
    thrust = torch.where(error.abs() < 0.5, desired.norm(dim=-1).clamp(max=env.max_thrust), 0.0)
    return torch.stack([thrust, turn], -1)


def straight_line(state: torch.Tensor, env, speed: float = 1.0, gain: float = 1.0) -> torch.Tensor:
    """Track the velocity ``speed`` (g - p) / |g - p| with gain ``gain``, gravity cancelled."""
    to_goal = state[:, 5:7] - state[:, :2]
    wanted = speed * to_goal / to_goal.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    return steer(gain * (wanted - state[:, 2:4]) - env.gravity(state[:, :2]), state, env)


def potential_field(state: torch.Tensor, env, speed: float = 1.0, gain: float = 1.0, reach: float = 2.0):
    """The straight-line controller with each planet i pushing the wanted velocity away from it,
    by speed (R_i + reach - d_i) / reach along the outward normal within d_i < R_i + reach (d_i the
    distance to the centre), plus a tangential part that slides around the planet toward the goal."""
    p = state[:, :2]
    to_goal = state[:, 5:7] - p
    wanted = speed * to_goal / to_goal.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    for planet in env.layout.planets:
        offset = p - torch.tensor([planet.x, planet.y], dtype=p.dtype)
        distance = offset.norm(dim=-1, keepdim=True)
        normal = offset / distance
        push = ((planet.radius + reach - distance) / reach).clamp(min=0.0)
        tangent = torch.stack([-normal[:, 1], normal[:, 0]], -1)
        tangent = tangent * torch.sign((tangent * to_goal).sum(-1, keepdim=True) + 1e-9)
        wanted = wanted + speed * push * (1.5 * normal + tangent)
    return steer(gain * (wanted - state[:, 2:4]) - env.gravity(p), state, env)


@torch.no_grad()
def tracks(policy: Callable, pairs: int = 8) -> list[torch.Tensor]:
    """The positions [T, 2] of the first ``pairs`` judged pairs flown by ``policy``, each to its end."""
    env = judge_env()
    state = env.reset()["state"][:pairs]
    alive, path = torch.ones(pairs, dtype=torch.bool), [state[:, :2]]
    for _ in range(env.max_steps):
        action = torch.maximum(
            torch.minimum(policy(state, env).to(state.dtype), env.action_high), env.action_low
        )
        state = torch.where(alive.unsqueeze(-1), env.dynamics(state, action)[0], state)
        path.append(state[:, :2])
        alive &= ~env.is_terminal(state).squeeze(-1)
        if not bool(alive.any()):
            break
    positions = torch.stack(path, 1)
    return [p[: int((p[1:] != p[:-1]).any(-1).sum()) + 1] for p in positions]


def plot_tracks(policies: dict[str, Callable], path: Path | None = None, pairs: int = 8):
    """One panel per policy: the planets, the start and goal boxes and the tracks of the first ``pairs``
    judged pairs (a dot where each ends); saved to ``path`` if given. Returns the figure."""
    import matplotlib.pyplot as plt

    env = judge_env()
    layout = env.layout
    figure, axes = plt.subplots(1, len(policies), figsize=(3.2 * len(policies), 3.4), squeeze=False)
    for axis, (name, policy) in zip(axes[0], policies.items(), strict=True):
        for planet in layout.planets:
            axis.add_patch(plt.Circle((planet.x, planet.y), planet.radius, color="0.55"))
        for low, high, colour in (
            (layout.start_low, layout.start_high, "tab:blue"),
            (layout.goal_low, layout.goal_high, "tab:green"),
        ):
            axis.add_patch(plt.Rectangle(low, high[0] - low[0], high[1] - low[1], fill=False, color=colour))
        for track in tracks(policy, pairs):
            axis.plot(track[:, 0], track[:, 1], linewidth=0.9)
            axis.plot(track[-1, 0], track[-1, 1], "k.", markersize=3)
        w = layout.half_width
        axis.set(xlim=(-w, w), ylim=(-w, w), aspect="equal", title=name)
        axis.title.set_fontsize(8)
        axis.tick_params(labelsize=6)
    figure.tight_layout()
    if path is not None:
        figure.savefig(path, dpi=110)
    return figure


@torch.no_grad()
def plot_values(algorithms: dict[str, object], path: Path | None = None, points: int = 101):
    """max_u Q(x, u) over the map at rest, heading +x, goal (8, 0): one panel per algorithm, planets drawn;
    saved to ``path`` if given. Returns the figure."""
    import matplotlib.pyplot as plt

    env = judge_env()
    w = env.layout.half_width
    axis_values = torch.linspace(-w, w, points)
    yy, xx = torch.meshgrid(axis_values, axis_values, indexing="ij")
    state = torch.zeros(points, points, 7)
    state[..., 0], state[..., 1], state[..., 5] = xx, yy, 8.0
    figure, axes = plt.subplots(1, len(algorithms), figsize=(3.6 * len(algorithms), 3.2), squeeze=False)
    for axis, (name, algorithm) in zip(axes[0], algorithms.items(), strict=True):
        value = algorithm.value_and_action(env.observation_from_state(state).reshape(-1, 8))[0].reshape(
            points, points
        )
        mesh = axis.pcolormesh(xx, yy, value, shading="auto", cmap="viridis")
        figure.colorbar(mesh, ax=axis, shrink=0.8).ax.tick_params(labelsize=6)
        for planet in env.layout.planets:
            axis.add_patch(plt.Circle((planet.x, planet.y), planet.radius, fill=False, color="white"))
        axis.add_patch(plt.Circle((8.0, 0.0), env.layout.goal_radius, fill=False, color="red"))
        axis.set(aspect="equal", title=f"{name}: max_u Q, at rest, heading +x")
        axis.title.set_fontsize(7)
        axis.tick_params(labelsize=6)
    figure.tight_layout()
    if path is not None:
        figure.savefig(path, dpi=110)
    return figure


def on_grid(policy: Callable, per_dim: int = 3) -> Callable:
    """``policy`` with each action moved to the nearest point (in units of the action box) of the
    Q-learners' grid (``env.num_actions=per_dim``): whether the discrete action set suffices."""
    from rltorch.approximators.discretize import action_grid

    def snapped(state: torch.Tensor, env) -> torch.Tensor:
        grid = action_grid(env.action_low, env.action_high, per_dim).to(state.dtype)
        action = policy(state, env)
        distance = ((action.unsqueeze(1) - grid) / (env.action_high - env.action_low)).square().sum(-1)
        return grid[distance.argmin(-1)]

    return snapped


def learned(algorithm) -> Callable:
    def policy(state: torch.Tensor, env) -> torch.Tensor:
        return algorithm.value_and_action(env.observation_from_state(state).float())[1]

    return policy


def train_run(overrides: list[str], seed: int, steps: int, run_dir: Path) -> dict:
    from rltorch.training import compose_config, load_run, train

    cfg = compose_config(
        overrides
        + [
            f"seed={seed}",
            f"train.total_steps={steps}",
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
        "eval_success": [(int(e["env_steps"]), e.get("success_rate")) for e in history],
        "train_seconds": float(summary["train_wall_time_s"]),
    }


def percent(value) -> str:
    return f"{100 * value:.0f} %"


def table(rows: list[tuple[str, dict]]) -> str:
    lines = [
        "| policy | seed | success | crash | off map | timeout | fuel (delta-v) | time to goal | train s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, row in rows:
        time_to_goal = "-" if row["time_to_goal"] is None else f"{row['time_to_goal']:.1f}"
        lines.append(
            f"| {name} | {row.get('seed', '-')} | {percent(row['success'])} | {percent(row['crash'])} | "
            f"{percent(row['off_map'])} | {percent(row['timeout'])} | {row['fuel']:.2f} | {time_to_goal} | "
            f"{row.get('train_seconds', 0):.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=40_000, help="env steps per run")
    parser.add_argument("--quick", action="store_true", help="one seed, 2,000 steps: the plumbing only")
    parser.add_argument("--references-only", action="store_true", help="only the two reference controllers")
    parser.add_argument(
        "--tracks",
        nargs="*",
        metavar="NAME=RUN_DIR",
        help="only draw the tracks of the references and these runs' policies (docs/img/space_tracks.png) and the runs' values (space_values.png)",
    )
    args = parser.parse_args()
    if args.tracks is not None:
        import matplotlib

        matplotlib.use("Agg")
        from rltorch.training import load_run

        policies, algorithms = {"straight line": straight_line, "potential field": potential_field}, {}
        for item in args.tracks:
            name, run_dir = item.split("=", 1)
            algorithms[name] = load_run(run_dir)[1].algorithm
            policies[name] = learned(algorithms[name])
        plot_tracks(policies, ROOT / "docs" / "img" / "space_tracks.png")
        if algorithms:
            plot_values(algorithms, ROOT / "docs" / "img" / "space_values.png")
        return
    seeds, steps = (args.seeds[:1], 2_000) if args.quick else (args.seeds, args.steps)
    torch.set_num_threads(1)
    header = (
        f"command: python {' '.join(sys.argv)}\ntorch {torch.__version__}, 1 thread; judged on {JUDGE_PAIRS} "
        f"unseen start-goal pairs (env seed {JUDGE_SEED}), greedy, on the exact model\n"
    )
    print(header, flush=True)
    rows = [
        ("straight line (reference)", judge(straight_line)),
        ("potential field (reference)", judge(potential_field)),
        ("potential field on the 9-action grid (reference)", judge(on_grid(potential_field))),
    ]
    for name, row in rows:
        print(json.dumps({"policy": name, **row}), flush=True)
    started = time.perf_counter()
    if not args.references_only:
        with tempfile.TemporaryDirectory() as tmp:
            for setting, overrides in SETTINGS.items():
                for seed in seeds:
                    row = train_run(
                        overrides, seed, steps, Path(tmp) / f"{overrides[0].split('=')[1]}-{seed}"
                    )
                    rows.append((setting, row))
                    print(json.dumps({"policy": setting, **row}), flush=True)
    text = f"{header}\n{table(rows)}\n\ntraining wall time {time.perf_counter() - started:.0f} s, {steps:,} env steps per run\n"
    print(text)
    if not args.quick and not args.references_only:
        OUT_DIR.mkdir(parents=True, exist_ok=True)
        (OUT_DIR / "bench_space.md").write_text(text)
        (OUT_DIR / "bench_space.json").write_text(json.dumps([{"policy": n, **r} for n, r in rows]))


if __name__ == "__main__":
    main()
