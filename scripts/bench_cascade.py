"""Benchmark: the learned inner loop of the cascade cart-pole over seeds; prints a table.

    python scripts/bench_cascade.py [overrides of experiment=cartpole_cascade ...] [--seeds 0 1 2]

For each seed, ``experiment=cartpole_cascade`` is trained with that seed (``logger=quiet``, in a
temporary directory, ``eval.every=0`` so only the final evaluation runs; extra Hydra overrides
come after). Reported per seed, from the training summary: env steps, the seconds of simulated
interaction (env steps x tau = 0.02 s) and the training wall time (evaluation excluded). Then,
with the learned mean policy (the algorithm's ``eval_policy``, deterministic, no exploration):

- the 0.5 m step response of ``scripts/demo_cascade.py`` (from rest at x = 0, constant
  reference): rise time (10-90 %), overshoot, 2 % settling time ("not settled" when x is not
  within 2 % at the end), the largest |theta|, and whether |theta| stayed <= 0.2 rad throughout
  (and the episode did not terminate);
- 100 random starts, drawn by a generator seeded 987654 + seed (a seed the training, whose env
  is seeded ``seed``, and its evaluation, seeded ``eval.seed`` = 12345, never use): pole angle
  U[-0.1, 0.1] rad, cart U[-0.5, 0.5] m, velocities 0, reference U[reference_low, reference_high)
  (the env's range), the reference stepping to a new draw every ``reference_period`` (5 s), run
  for 20 s (1000 steps) in one batched env of 100 copies; reported: the fraction of copies that
  never terminate (|x| > 2.4 m or |theta| > 0.4 rad). The goal is 100 % in every seed.

Also, from checkpoints every 49,152 env steps: the first whose mean policy tracks the 0.5 m step
(no termination, |theta| <= 0.2 rad throughout, x within 5 % of the reference from some time on
to the end of the 20 s response), with its env steps, simulated and training seconds.

Medians over the seeds follow the table.
"""

from __future__ import annotations

import argparse
import math
import shlex
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp  # noqa: E402

from rltorch.envs import make_env  # noqa: E402
from rltorch.envs.response import STEP, step_metrics, step_response  # noqa: E402
from rltorch.training import checkpoint as ckpt  # noqa: E402
from rltorch.training import compose_config, train  # noqa: E402
from scripts.demo_cascade import parts_at  # noqa: E402

STARTS = 100  # random starts per seed
START_SEED = 987_654  # + seed: the generator of the random starts
DURATION_STEPS = 1000  # 20 s at tau = 0.02 s
THETA_START = 0.1  # rad, the pole angle box of the starts
X_START = 0.5  # m, the cart position box of the starts
THETA_LIMIT = 0.2  # rad, the step response's "stays within" bound
SCAN_EVERY = 12 * 4096  # env steps between the checkpoints scanned for the first tracking policy


def env_kwargs(cfg) -> dict:
    kwargs = dict(cfg.env.kwargs or {})
    if cfg.env.max_steps is not None:
        kwargs["max_steps"] = int(cfg.env.max_steps)
    return kwargs


@torch.no_grad()
def random_starts(cfg, policy, seed: int) -> dict:
    """The fraction of STARTS random starts that never terminate in DURATION_STEPS steps."""
    kwargs = env_kwargs(cfg)
    kwargs["max_steps"] = max(int(kwargs.get("max_steps", DURATION_STEPS)), DURATION_STEPS)
    env = make_env("cartpole_cascade", batch_size=STARTS, seed=START_SEED + seed, **kwargs)
    gen = torch.Generator().manual_seed(START_SEED + seed)

    def uniform(low: float, high: float) -> torch.Tensor:
        return low + (high - low) * torch.rand(STARTS, generator=gen)

    state = torch.zeros(STARTS, 4)
    state[:, 0] = uniform(-X_START, X_START)
    state[:, 2] = uniform(-THETA_START, THETA_START)
    x_ref = uniform(env.reference_low, env.reference_high).unsqueeze(-1)
    td = env.reset(TensorDict({"state": state, "x_ref": x_ref}, batch_size=[STARTS]), set_state=True)
    fell = torch.zeros(STARTS, dtype=torch.bool)
    max_theta = torch.zeros(STARTS)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(DURATION_STEPS):
            td = env.step(policy(td))
            nxt = td["next"]
            alive = ~fell
            max_theta = torch.where(alive, torch.maximum(max_theta, nxt["state"][:, 2].abs()), max_theta)
            fell |= nxt["terminated"][:, 0]
            td = step_mdp(td)
    return {
        "starts": STARTS,
        "stayed_up": int((~fell).sum()),
        "fraction_up": float((~fell).float().mean()),
        "max_abs_theta_rad": float(max_theta[~fell].max()) if (~fell).any() else math.nan,
    }


def tracks(response: dict, metrics: dict) -> bool:
    """The step is tracked: no termination, |theta| <= THETA_LIMIT throughout, and x within
    5 % of the reference from some time on to the end of the 20 s response."""
    return (
        not response["terminated"]
        and metrics["max_abs_theta_rad"] <= THETA_LIMIT
        and math.isfinite(metrics["settling_time_5pct_s"])
    )


def first_tracking(cfg, checkpoints: list[Path], tau: float) -> dict:
    """The first checkpoint whose mean policy tracks the 0.5 m step: its env steps, simulated and
    training seconds (None where none does)."""
    for path in checkpoints:
        parts = parts_at(cfg, path)
        response = step_response(cfg, parts.algorithm.eval_policy)
        if tracks(response, step_metrics(response["t"], response["x"], response["theta"])):
            counters = ckpt.load_checkpoint(path)["counters"]
            steps = int(counters["env_steps"])
            train_s = float(counters["wall_time_s"]) - float(counters["eval_wall_time_s"])
            return {"track_steps": steps, "track_simulated_s": steps * tau, "track_train_s": train_s}
    return {"track_steps": None, "track_simulated_s": None, "track_train_s": None}


def bench_seed(seed: int, overrides: list[str]) -> dict:
    cfg = compose_config(
        [
            "experiment=cartpole_cascade",
            f"seed={seed}",
            "logger=quiet",
            "eval.every=0",
            f"checkpoint.every={SCAN_EVERY}",
            "checkpoint.keep=1000",
            *overrides,
        ]
    )
    tau = float(make_env("cartpole_cascade", batch_size=1, seed=0, **env_kwargs(cfg)).tau)
    with tempfile.TemporaryDirectory() as tmp:
        summary = train(cfg, Path(tmp) / "run")
        parts = parts_at(cfg, Path(summary["final_checkpoint"]))
        first = first_tracking(cfg, ckpt.list_checkpoints(Path(tmp) / "run" / "checkpoints"), tau)
    policy = parts.algorithm.eval_policy
    response = step_response(cfg, policy)
    metrics = step_metrics(response["t"], response["x"], response["theta"])
    starts = random_starts(cfg, policy, seed)
    return {
        "seed": seed,
        "env_steps": int(summary["env_steps"]),
        "simulated_s": int(summary["env_steps"]) * tau,
        "train_s": float(summary["train_wall_time_s"]),
        "eval_return": float(summary["eval"]["return_mean"]),
        "rise_s": metrics["rise_time_s"],
        "overshoot_pct": metrics["overshoot_pct"],
        "settling_s": metrics["settling_time_2pct_s"],
        "max_theta": metrics["max_abs_theta_rad"],
        "step_fell": bool(response["terminated"]),
        "within": metrics["max_abs_theta_rad"] <= THETA_LIMIT and not response["terminated"],
        "duration_s": metrics["duration_s"],
        "final_x": metrics["final_x_m"],
        **{f"starts_{key}": value for key, value in starts.items()},
        **first,
    }


def tracked(row: dict) -> str:
    if row["track_steps"] is None:
        return "never"
    return f"{row['track_steps']:,} ({row['track_simulated_s']:,.0f} s, {row['track_train_s']:.1f} s)"


def fmt(value: float, spec: str, missing: str = "n/a") -> str:
    return missing if value is None or not math.isfinite(value) else format(value, spec)


def median(values) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return statistics.median(finite) if finite else math.nan


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of experiment=cartpole_cascade")
    args = parser.parse_args(argv)
    print("command:", shlex.join(["python", *sys.argv]))
    print(
        f"experiment=cartpole_cascade, logger=quiet, eval.every=0{''.join(' ' + o for o in args.overrides)}; "
        f"mean policy; {STEP} m step from rest; {STARTS} random starts (generator seed {START_SEED} + seed): "
        f"|theta| <= {THETA_START} rad, |x| <= {X_START} m, velocities 0, reference in the env's range "
        f"stepping every reference_period, {DURATION_STEPS} steps\n",
        flush=True,
    )
    rows = []
    for seed in args.seeds:
        row = bench_seed(seed, args.overrides)
        rows.append(row)
        print(
            f"seed {seed}: {row['env_steps']} env steps, {row['train_s']:.1f} s training, final eval return "
            f"{row['eval_return']:.2f}; step: rise {fmt(row['rise_s'], '.2f')} s, overshoot "
            f"{row['overshoot_pct']:.1f} %, 2% settling {fmt(row['settling_s'], '.2f', 'not settled')}, "
            f"max |theta| {row['max_theta']:.3f} rad, x at {row['duration_s']:.0f} s = {row['final_x']:.3f} m"
            f"{' (fell)' if row['step_fell'] else ''}; starts: "
            f"{row['starts_stayed_up']}/{row['starts_starts']} stay up",
            flush=True,
        )
    print(
        "\n| seed | first tracks the step: env steps (simulated s, training s) | env steps | simulated s "
        "| training s | rise s | overshoot % | 2% settling s "
        f"| max abs theta rad | stays within {THETA_LIMIT} rad | {STARTS} starts up for 20 s |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|---:|")
    for row in rows:
        print(
            f"| {row['seed']} | {tracked(row)} | {row['env_steps']} | {row['simulated_s']:.0f} | {row['train_s']:.1f} | "
            f"{fmt(row['rise_s'], '.2f')} | {row['overshoot_pct']:.1f} | "
            f"{fmt(row['settling_s'], '.2f', 'not settled')} | {row['max_theta']:.3f} | "
            f"{'yes' if row['within'] else 'no'} | {row['starts_fraction_up'] * 100:.0f} % |"
        )
    settled = [r for r in rows if math.isfinite(r["settling_s"])]
    print(
        f"| median | {median(r['track_steps'] for r in rows):.0f} | {median(r['env_steps'] for r in rows):.0f} | {median(r['simulated_s'] for r in rows):.0f} | "
        f"{median(r['train_s'] for r in rows):.1f} | {fmt(median(r['rise_s'] for r in rows), '.2f')} | "
        f"{median(r['overshoot_pct'] for r in rows):.1f} | "
        f"{fmt(median(r['settling_s'] for r in settled), '.2f')} ({len(settled)}/{len(rows)} settled) | "
        f"{median(r['max_theta'] for r in rows):.3f} | {sum(r['within'] for r in rows)}/{len(rows)} | "
        f"{median(r['starts_fraction_up'] for r in rows) * 100:.0f} % |"
    )
    every = all(r["starts_fraction_up"] == 1.0 for r in rows)
    print(
        f"\ngoal (100 % of the {STARTS} starts stay up for 20 s in every seed): "
        f"{'met' if every else 'not met'} "
        f"({sum(r['starts_fraction_up'] == 1.0 for r in rows)}/{len(rows)} seeds at 100 %)"
    )
    return rows


if __name__ == "__main__":
    main()
