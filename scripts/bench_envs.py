"""Env throughput: batched torch pendulums through TorchRL vs Gymnasium's Pendulum-v1.

Each row runs for a fixed wall budget after a short warm-up and prints env steps/s (one step of
one copy counts as one step). Rows for TorchPendulumEnv:
  rollout        env.rollout(T, break_when_any_done=False), random actions from the action spec
  step_mdp loop  env.rand_action; env.step; step_mdp (what a hand-written loop does)
  maybe_reset    env.rand_action; env.step_and_maybe_reset (what a Collector does)
  _step          env._step on a prepared tensordict (physics + tensordict packing, no checks)
  dynamics       env.dynamics(state, action) on bare tensors (the physics alone)
Gymnasium rows: gym.make("Pendulum-v1") with an env.step loop on numpy actions, and
gymnasium.vector.SyncVectorEnv with 8 copies.

    python scripts/bench_envs.py --seconds 2 --copies 1 64 1024 4096
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs.utils import step_mdp

from rltorch.envs.pendulum import DCMotorPendulumEnv, TorchPendulumEnv


def timed(run_chunk: Callable[[], int], seconds: float, warmup: int = 3) -> float:
    """Steps/s of repeated ``run_chunk()`` calls (each returns the env steps it made)."""
    for _ in range(warmup):
        run_chunk()
    steps = 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        steps += run_chunk()
    return steps / elapsed


def torch_rows(env_cls, copies: int, seconds: float, horizon: int):
    env = env_cls(copies, seed=0)

    def rollout():
        env.rollout(horizon, break_when_any_done=False)
        return horizon * copies

    td_loop = env.reset()

    def step_mdp_loop():
        nonlocal td_loop
        for _ in range(horizon):
            td_loop = step_mdp(env.step(env.rand_action(td_loop)))
        return horizon * copies

    td_reset = env.reset()

    def maybe_reset_loop():
        nonlocal td_reset
        for _ in range(horizon):
            _, td_reset = env.step_and_maybe_reset(env.rand_action(td_reset))
        return horizon * copies

    action = env.action_spec.rand()
    td_raw = env.reset().set("action", action)

    def raw_step():
        nonlocal td_raw
        for _ in range(horizon):
            td_raw = env._step(td_raw).set("action", action)
        return horizon * copies

    state = env.reset()["state"]

    def dynamics():
        nonlocal state
        for _ in range(horizon):
            state, _ = env.dynamics(state, action)
        return horizon * copies

    name = env_cls.__name__
    yield f"{name} rollout", copies, timed(rollout, seconds)
    yield f"{name} step_mdp loop", copies, timed(step_mdp_loop, seconds)
    yield f"{name} maybe_reset", copies, timed(maybe_reset_loop, seconds)
    yield f"{name} _step", copies, timed(raw_step, seconds)
    yield f"{name} dynamics", copies, timed(dynamics, seconds)


def gym_single(seconds: float, horizon: int) -> float:
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-2, 2, (horizon, 1)).astype(np.float32)

    def chunk():
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return horizon

    return timed(chunk, seconds)


def gym_sync_vector(copies: int, seconds: float, horizon: int) -> float:
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1") for _ in range(copies)])
    envs.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-2, 2, (horizon, copies, 1)).astype(np.float32)

    def chunk():
        for action in actions:
            envs.step(action)
        return horizon * copies

    return timed(chunk, seconds)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="wall budget per row")
    parser.add_argument("--copies", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--horizon", type=int, default=100, help="steps per timed chunk")
    parser.add_argument("--dc-motor", action="store_true", help="also time DCMotorPendulumEnv")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    print(f"command: {shlex.join([sys.executable, *sys.argv])}")
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, "
        f"{os.cpu_count()} cpus ({platform.processor() or platform.machine()}), "
        f"gymnasium {gym.__version__}, {args.seconds:g} s per row"
    )
    print()

    rows = [("gymnasium Pendulum-v1", 1, gym_single(args.seconds, args.horizon))]
    rows.append(("gymnasium SyncVectorEnv", 8, gym_sync_vector(8, args.seconds, args.horizon)))
    env_classes = [TorchPendulumEnv] + ([DCMotorPendulumEnv] if args.dc_motor else [])
    for env_cls in env_classes:
        for copies in args.copies:
            rows.extend(torch_rows(env_cls, copies, args.seconds, args.horizon))

    reference = rows[0][2]
    print("| backend | copies | steps/s | ratio vs gym single |")
    print("|---|---:|---:|---:|")
    for backend, copies, rate in rows:
        print(f"| {backend} | {copies} | {rate:,.0f} | {rate / reference:.2f} |")


if __name__ == "__main__":
    main()
