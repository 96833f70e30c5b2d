"""Fuzzy Q-iteration (rltorch.planning.fuzzy): fixed points, independence of theta0, bad input,
and greedy policies on Pendulum-v1 and the DC-motor pendulum."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from rltorch.approximators import FuzzyGrid
from rltorch.envs import DCMotorPendulumEnv, TorchPendulumEnv
from rltorch.errors import ConfigError
from rltorch.planning.fuzzy import (
    PENDULUM_EVAL_SEED,
    dc_motor_starts,
    dc_motor_swing_up,
    fuzzy_memberships,
    fuzzy_q_iteration,
    pendulum_twin_returns,
    pendulum_v1_returns,
)

A = np.array([[1.0, 0.1], [-0.2, 0.9]])
B = np.array([0.0, 0.5])


def linear_model(state, action):
    """x' = A x + B u, r = -(x_1^2 + 0.5 x_2^2) - 0.1 u^2 (leaves the box: clamped by phi)."""
    a = torch.as_tensor(A, dtype=state.dtype)
    b = torch.as_tensor(B, dtype=state.dtype)
    next_state = state @ a.T + action[..., :1] * b
    reward = -(state[..., 0] ** 2 + 0.5 * state[..., 1] ** 2) - 0.1 * action[..., 0] ** 2
    return next_state, reward.unsqueeze(-1)


def numpy_memberships(low, high, counts, x):
    """Dense phi [n, N] from the triangular hats, written independently of rltorch."""
    axes = [np.linspace(lo, hi, c) for lo, hi, c in zip(low, high, counts)]
    cores = np.array(list(itertools.product(*axes)))
    spacing = (np.asarray(high) - np.asarray(low)) / (np.asarray(counts) - 1)
    x = np.clip(x, low, high)
    hats = np.clip(1 - np.abs(x[:, None, :] - cores[None]) / spacing, 0, None)
    return cores, hats.prod(-1)


def test_sparse_memberships_match_fuzzy_grid():
    grid = FuzzyGrid([-math.pi, -8.0], [math.pi, 8.0], [7, 5])
    generator = torch.Generator().manual_seed(11)
    x = (torch.rand(500, 2, generator=generator) * 2 - 1) * torch.tensor([4.0, 10.0])
    x = torch.cat([x, grid.low.unsqueeze(0), grid.high.unsqueeze(0), torch.tensor([[0.0, 0.0]])])
    index, weight = fuzzy_memberships(grid, x)
    assert index.shape == weight.shape == (503, 4)
    dense = torch.zeros(503, grid.num_features).scatter_add(-1, index, weight)
    torch.testing.assert_close(dense, grid(x), atol=1e-6, rtol=0)
    torch.testing.assert_close(weight.sum(-1), torch.ones(503), atol=1e-6, rtol=0)


def test_fixed_point_matches_dense_numpy_value_iteration():
    low, high, counts = [-1.0, -2.0], [1.0, 2.0], [5, 4]
    actions = [-1.0, 0.0, 1.0]
    gamma = 0.9
    result = fuzzy_q_iteration(
        linear_model,
        FuzzyGrid(low, high, counts),
        actions,
        gamma,
        tol=1e-14,
        dtype=torch.float64,
    )
    assert bool(result.converged) and not bool(result.diverged)
    # Independent reference: dense P[i, u, j] = phi_j(f(x_i, u)) in numpy, plain value iteration.
    low32 = np.float32(low).astype(np.float64)
    high32 = np.float32(high).astype(np.float64)
    cores, _ = numpy_memberships(low32, high32, counts, np.zeros((1, 2)))
    u = np.array(actions)
    nxt = cores[:, None, :] @ A.T + u[None, :, None] * B  # [N, M, 2]
    reward = -(cores[:, 0:1] ** 2 + 0.5 * cores[:, 1:2] ** 2) - 0.1 * u[None] ** 2
    _, phi = numpy_memberships(low32, high32, counts, nxt.reshape(-1, 2))
    P = phi.reshape(len(cores), len(u), len(cores))
    theta = np.zeros((len(cores), len(u)))
    for _ in range(100_000):
        new = reward + gamma * np.einsum("iuj,jv->iuv", P, theta).max(-1)
        done = np.abs(new - theta).max() < 1e-13
        theta = new
        if done:
            break
    assert np.abs(result.theta.numpy() - theta).max() < 1e-9
    assert float(np.abs(theta).max()) > 1.0  # a non-trivial fixed point
    # At the cores phi is one-hot, so Q(x_i, .) = theta_i.
    torch.testing.assert_close(result.q_values(result.cores), result.theta, atol=1e-12, rtol=0)
    assert result.greedy_action(result.cores[:3]).shape == (3, 1)


@pytest.mark.parametrize("substeps", [1, 3])
def test_closed_form_for_a_model_that_stays_put(substeps):
    """f(x, u) = x: theta_{i,u} = (r_{i,u} (1 - g^k) + g^k max_u' r_{i,u'}) / (1 - g)."""
    gamma = 0.8

    def stay(state, action):
        reward = -state[..., 0].abs() - 2 * state[..., 1] ** 2 - (action[..., 0] - 0.3) ** 2
        return state, reward.unsqueeze(-1)

    grid = FuzzyGrid([-1.0, -1.0], [1.0, 1.0], [4, 3])
    actions = torch.tensor([-1.0, 0.0, 0.5])
    result = fuzzy_q_iteration(stay, grid, actions, gamma, substeps=substeps, tol=1e-14, dtype=torch.float64)
    cores = result.cores
    r = -cores[:, :1].abs() - 2 * cores[:, 1:] ** 2 - (actions.double()[None] - 0.3) ** 2
    g_k = gamma**substeps
    expected = (r * (1 - g_k) + g_k * r.max(-1, keepdim=True).values) / (1 - gamma)
    torch.testing.assert_close(result.theta, expected, atol=1e-11, rtol=0)


def test_fixed_point_does_not_depend_on_theta0():
    env = TorchPendulumEnv()
    generator = torch.Generator().manual_seed(3)
    runs = []
    for scale in (1.0, 1e4):
        theta0 = scale * torch.randn(11 * 11, 3, generator=generator, dtype=torch.float64)
        runs.append(fuzzy_q_iteration(env, 11, 3, 0.95, tol=1e-13, theta0=theta0, dtype=torch.float64))
    assert all(bool(r.converged) for r in runs)
    assert runs[0].iterations != runs[1].iterations  # really different starts
    assert (runs[0].theta - runs[1].theta).abs().max() < 1e-6
    assert runs[0].theta.abs().max() > 100


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(grid=[1, 21]), "grid"),
        (dict(grid=1), "grid"),
        (dict(grid=[21, 21, 21]), "grid"),
        (dict(grid="21"), "grid"),
        (dict(grid=FuzzyGrid([-1.0], [1.0], 5)), "grid"),
        (dict(gamma=1.0), "gamma"),
        (dict(gamma=-0.1), "gamma"),
        (dict(gamma=float("nan")), "gamma"),
        (dict(actions=0), "actions"),
        (dict(actions=1), "actions"),
        (dict(actions=[]), "actions"),
        (dict(actions=[0.0, float("inf")]), "actions"),
        (dict(substeps=0), "substeps"),
        (dict(substeps=1.5), "substeps"),
        (dict(substeps=True), "substeps"),
        (dict(theta0=torch.zeros(3, 3)), "theta0"),
        (dict(dtype=torch.float16), "dtype"),
        (dict(tol=-1.0), "tol"),
        (dict(max_iterations=0), "max_iterations"),
    ],
)
def test_bad_inputs_raise_one_config_error_naming_the_argument(kwargs, field):
    args = dict(grid=5, actions=3, gamma=0.9) | kwargs
    with pytest.raises(ConfigError, match=rf"^{field} must") as info:
        fuzzy_q_iteration(
            TorchPendulumEnv(), args.pop("grid"), args.pop("actions"), args.pop("gamma"), **args
        )
    assert "got" in str(info.value)


def test_greedy_policy_beats_zero_torque_on_gymnasium_pendulum():
    env = TorchPendulumEnv()
    result = fuzzy_q_iteration(env, 21, 5, 0.99)
    assert bool(result.converged)
    assert 300 < int(result.iterations) < 500  # measured: 400
    greedy = pendulum_v1_returns(result, 30)
    zero = pendulum_v1_returns(lambda s: torch.zeros(s.shape[0], 1), 30)
    # Measured on these 30 starts (seed PENDULUM_EVAL_SEED): greedy -140.7, zero torque -1204.0.
    assert greedy.mean() > -150
    assert zero.mean() < -1100
    # The torch twin from the same starts gives the same returns.
    twin = pendulum_twin_returns(result, 30, seed=PENDULUM_EVAL_SEED)
    assert (twin - greedy).abs().max() < 0.1


def test_swing_up_needs_resolution_on_the_dc_motor_pendulum():
    env = DCMotorPendulumEnv(dtype=torch.float64)
    starts = dc_motor_starts(20)
    assert ((starts[:, 0].abs() - math.pi).abs() <= 0.2).all() and (starts[:, 1].abs() <= 1).all()
    fine = fuzzy_q_iteration(env, 41, 9, 0.98, substeps=2)
    coarse = fuzzy_q_iteration(env, 21, 9, 0.98, substeps=2)
    fine_stats, coarse_stats = dc_motor_swing_up(fine, 20), dc_motor_swing_up(coarse, 20)
    # Measured: 41 x 41 swings all 20 starts up (the last settles at 1.6 s; mean |theta| over
    # the last second 0.085), 21 x 21 none (0.20).
    assert fine_stats.success_rate == 1.0
    assert fine_stats.reach_time.max() < 2.0
    assert coarse_stats.success_rate == 0.0
    assert fine_stats.final_error.mean() < coarse_stats.final_error.mean()


# --- the planner as a training-app run: algo=fuzzy_q_iteration -------------------------------------

PLANNER_BASE = ["experiment=pendulum_fuzzy_q_iteration", "logger.progress=false", "logger.video=false"]
PLANNER = [*PLANNER_BASE, "approximator.num_points=[11,11]", "eval.episodes=8"]


@pytest.mark.slow
def test_the_planner_run_computes_the_planning_apis_fixed_point_and_logs_like_any_run(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rltorch.training import compose_config, train

    cfg = compose_config([*PLANNER, "eval.every=100", "eval.episodes=8", "logger.surfaces_every=100"])
    summary = train(cfg, tmp_path / "run")
    assert summary["env_steps"] == 0 and summary["algo"] == "fuzzy_q_iteration"
    theta = torch.load(summary["final_checkpoint"], weights_only=True)["algorithm"]["modules"]["theta"]
    env = TorchPendulumEnv()
    reference = fuzzy_q_iteration(env, 11, 5, 0.99, tol=1e-6)  # the planning API, by itself
    assert summary["updates"] == int(reference.iterations)
    torch.testing.assert_close(theta, reference.theta, rtol=0, atol=1e-4)
    zero_torque = evaluate_zero_torque(cfg)
    assert summary["eval"]["return_mean"] > zero_torque + 300  # swings up where doing nothing cannot
    events = EventAccumulator(
        str(tmp_path / "run" / "tensorboard"), size_guidance={"images": 0, "scalars": 0}
    )
    events.Reload()
    assert {"values/change", "values/q_mean", "eval/return_mean"} <= set(events.Tags()["scalars"])
    assert "surfaces/value_policy" in events.Tags()["images"]
    change = [e.value for e in events.Scalars("values/change")]
    assert change[-1] <= 1e-5 and change[-1] < change[0]
    steps = [e.step for e in events.Scalars("eval/return_mean")]
    assert steps == [*range(100, summary["updates"], 100), summary["updates"]]


def evaluate_zero_torque(cfg) -> float:
    from rltorch.envs.build import build_env
    from rltorch.training.evaluation import evaluate

    env = build_env(cfg.env, num_envs=cfg.eval.episodes, seed=cfg.eval.seed, discrete=True)
    middle = cfg.env.num_actions // 2  # the action grid's 0 N m
    result = evaluate(
        env, lambda td: td.set("action", torch.full(td.batch_size, middle)), max_steps=200, seed=cfg.eval.seed
    )
    return result.return_mean


@pytest.mark.slow
def test_a_killed_planner_run_resumes_to_the_same_fixed_point(tmp_path, monkeypatch):
    from rltorch.training import compose_config, train, trainer

    cfg = compose_config([*PLANNER, "checkpoint.every=50", "eval.every=0"])
    reference = train(cfg, tmp_path / "reference")
    original = trainer.Trainer.save

    def save_then_die(self):
        path = original(self)
        if self.counters.updates == 100:
            raise KeyboardInterrupt
        return path

    monkeypatch.setattr(trainer.Trainer, "save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "killed")
    monkeypatch.setattr(trainer.Trainer, "save", original)
    summary = train(cfg, tmp_path / "killed", resume=True)
    assert summary["updates"] == reference["updates"] and summary["segments"] == 2
    assert summary["eval"] == reference["eval"]
    load = lambda s: torch.load(s["final_checkpoint"], weights_only=True)["algorithm"]["modules"]["theta"]  # noqa: E731
    assert torch.equal(load(summary), load(reference))


@pytest.mark.parametrize(
    "overrides, key",
    [
        (["algo=fuzzy_q_iteration", "approximator=mlp"], "approximator=fuzzy"),
        ([*PLANNER_BASE, "env=cartpole"], "model"),
        ([*PLANNER_BASE, "algo.dtype=float16"], "algo.dtype"),
        ([*PLANNER_BASE, "algo.tol=0"], "algo.tol"),
        ([*PLANNER_BASE, "algo.substeps=0"], "algo.substeps"),
        ([*PLANNER_BASE, "approximator.num_points=[1,11]"], "approximator.num_points"),
    ],
)
def test_bad_planner_input_is_one_config_error_naming_it(tmp_path, overrides, key):
    from rltorch.training import compose_config, train

    with pytest.raises(ConfigError, match=key.replace(".", r"\.").replace("[", r"\[")):
        train(compose_config(overrides), tmp_path / "run")
    assert not (tmp_path / "run").exists()
