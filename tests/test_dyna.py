"""A model of the system (deck 000 slide 57) and Dyna: the learned ensemble against the torch
pendulum's exact dynamics, imagined transitions from the exact model against real ones, exact
resume of a run with a learned model, and the bad inputs."""

from __future__ import annotations

import copy
import math

import pytest
import torch
from tensordict import TensorDict

from rltorch.approximators.features import OnInput, RBFGrid
from rltorch.envs import TorchPendulumEnv
from rltorch.errors import ConfigError
from rltorch.models.dynamics import EnsembleDynamics, ExactModel, LocalLinearDynamics, one_step_error
from rltorch.training import compose_config, train
from rltorch.training.parts import build_parts

DDPG_ON_TORCH_PENDULUM = [
    "experiment=pendulum_actor_critic_replay",
    "env=pendulum",
    "env.num_envs=4",
    "algo.frames_per_batch=8",
    "algo.learning_starts=64",
    "logger=quiet",
]


def pendulum_transitions(count: int, seed: int):
    """Uniform states over the box, uniform torques: (z, u, z', r) of TorchPendulumEnv's dynamics."""
    generator = torch.Generator().manual_seed(seed)
    space = TorchPendulumEnv.state_space()
    low, high = space.low, space.high
    state = low + (high - low) * torch.rand(count, 2, generator=generator)
    action = 4 * torch.rand(count, 1, generator=generator) - 2
    env = TorchPendulumEnv(batch_size=1, seed=0)
    next_state, reward = env.dynamics(state, action)
    return space.to_observation(state), action, space.to_observation(next_state), reward


def test_the_ensemble_recovers_the_torch_pendulums_dynamics_from_random_transitions():
    """3 x (64, 64) members, 600 Adam steps on 4,000 random transitions: on 2,000 others the one-step
    RMSE of z' = (cos, sin, thetadot)' is under 0.06 (predicting z' = z: 0.34) and of r under 0.3
    (the rewards' spread: 3.5); the exact model's is float round-off."""
    torch.manual_seed(0)
    train_data, test_data = pendulum_transitions(4000, 1), pendulum_transitions(2000, 2)
    model = EnsembleDynamics(3, 1, ensemble=3, hidden=(64, 64))
    model.fit_statistics(*train_data)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(600):
        index = torch.randint(4000, (256,))
        loss = model.loss(*(array[index] for array in train_data))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    errors = one_step_error(model, *test_data)
    unchanged = float((test_data[2] - test_data[0]).square().mean().sqrt())
    assert unchanged > 0.3 and float(test_data[3].std()) > 3
    assert errors["observation_rmse"] < 0.06, errors
    assert errors["reward_rmse"] < 0.3, errors
    space = TorchPendulumEnv.state_space()
    exact = ExactModel(TorchPendulumEnv(batch_size=1).dynamics, space.from_observation, space.to_observation)
    assert one_step_error(exact, *test_data)["observation_rmse"] < 1e-5


def lqr_transitions(env, count: int, seed: int):
    """States uniform over the declared box |x| <= 4, actions over |u| <= 10: (x, u, x', r) of the LQR."""
    generator = torch.Generator().manual_seed(seed)
    state = (torch.rand(count, 1, generator=generator) * 2 - 1) * 4
    action = (torch.rand(count, 1, generator=generator) * 2 - 1) * 10
    return (state, action, *env.dynamics(state, action))


def as_rows(observation, action, next_observation, reward) -> TensorDict:
    return TensorDict(
        {
            "observation": observation,
            "action": action,
            "next": {"observation": next_observation, "reward": reward},
        },
        batch_size=[observation.shape[0]],
    )


def test_local_linear_models_recover_the_lqrs_a_and_b():
    """model=local_linear on env=lqr (a = 0.9, b = 0.5, q = 1, r = 0.1), fed 2,000 random transitions
    through Dyna's observe in 20 batches: on 500 others its linearisation dx'/dx is a to 1e-3 and
    dx'/du is b to 1e-5 at every point, every local B_i is b to 1e-5, and the one-step RMSE of x' and
    of r (local quadratic rewards hold -(q x^2 + r u^2) exactly) is under 1e-3. The held-out error is
    logged from the second batch on, and no rows are imagined before the first fit."""
    cfg = compose_config(
        [
            "experiment=pendulum_actor_critic_replay",
            "env=lqr",
            "+env.kwargs.a=0.9",
            "+env.kwargs.b=0.5",
            "+env.kwargs.r=0.1",
            "model=local_linear",
            "model.refit_every=1",
            "logger=quiet",
        ]
    )
    parts = build_parts(cfg, env_seed=0)
    dyna, env = parts.algorithm.dyna, parts.env.base_env
    model = dyna.model
    assert isinstance(model, LocalLinearDynamics) and dyna.scalars() == {}
    assert dyna.mix(as_rows(*lqr_transitions(env, 8, 0))).shape == (8,) and not dyna.ready
    assert dyna.scalars() == {"model/imagined_share": 0.0}
    train_rows = lqr_transitions(env, 2000, 1)
    for start in range(0, 2000, 100):
        dyna.observe(as_rows(*(array[start : start + 100] for array in train_rows)))
    assert int(model.count) == 2000 and 0 < dyna.errors["observation_rmse"] < 1e-3
    state, action, next_state, reward = lqr_transitions(env, 500, 2)
    state.requires_grad_(True)
    action.requires_grad_(True)
    predicted, predicted_reward = model(state, action)
    d_state, d_action = torch.autograd.grad(predicted.sum(), [state, action])
    assert (d_state - 0.9).abs().max() < 1e-3 and (d_action - 0.5).abs().max() < 1e-5
    local = model.weight_dynamics.reshape(model.features.num_features, 3)  # rows (c_i, A_i - 1, B_i)
    assert (local[:, 2] - 0.5).abs().max() < 1e-5
    errors = one_step_error(model, state.detach(), action.detach(), next_state, reward)
    assert errors["observation_rmse"] < 1e-3 and errors["reward_rmse"] < 1e-3, errors
    mixed = dyna.mix(as_rows(state.detach()[:64], action.detach()[:64], next_state[:64], reward[:64]))
    assert mixed.shape == (64,) and dyna.scalars()["model/imagined_share"] == 0.5


def test_local_linear_models_predict_the_torch_pendulum_to_a_stated_error():
    """7 x 7 RBFs over (theta, thetadot), ridge 1e-3, fitted on 4,000 random transitions: on 2,000
    others the one-step RMSE of z' = (cos, sin, thetadot)' is under 0.025 (measured 0.019; predicting
    z' = z: 0.34; the ensemble of the test above: under 0.06) and of r under 0.15 (measured 0.12)."""
    space = TorchPendulumEnv.state_space()
    grid = RBFGrid(space.low, space.high, 7, periodic=space.periodic, normalized=True)
    model = LocalLinearDynamics(OnInput(grid, space.from_observation, 3), 3, 1, ridge=1e-3, refit_every=4000)
    train_data, test_data = pendulum_transitions(4000, 1), pendulum_transitions(2000, 2)
    model.add(*train_data)
    errors = one_step_error(model, *test_data)
    assert errors["observation_rmse"] < 0.025 and errors["reward_rmse"] < 0.15, errors


def test_local_linear_models_step_the_dc_motors_wrapped_angle_across_the_wrap():
    """The DC motor's observation is its state, theta wrapped to [-pi, pi). model=local_linear built for
    it (7 x 7 RBFs) and fed 50,000 uniform transitions (about 400 of them across the wrap): on 20,000
    others theta' is predicted to 1e-4 rad within 0.3 rad of the wrap as elsewhere (theta' - theta taken
    modulo 2 pi; with the plain difference the mean error was 0.59 rad near the wrap and 0.065
    elsewhere), and every prediction lies in [-pi, pi)."""
    cfg = compose_config(
        [
            "experiment=pendulum_actor_critic_replay",
            "env=dc_motor_pendulum",
            "model=local_linear",
            "logger=quiet",
        ]
    )
    parts = build_parts(cfg, env_seed=0)
    model, dynamics = parts.algorithm.dyna.model, parts.info.model
    assert isinstance(model, LocalLinearDynamics) and model.periodic == (0,)

    def transitions(count: int, seed: int):
        generator = torch.Generator().manual_seed(seed)
        state = torch.stack(
            [
                (2 * torch.rand(count, generator=generator) - 1) * math.pi,
                (2 * torch.rand(count, generator=generator) - 1) * 20,
            ],
            -1,
        )
        action = 3 * (2 * torch.rand(count, 1, generator=generator) - 1)
        next_state, reward = dynamics(state, action)
        return state, action, next_state, reward.reshape(-1, 1)

    train_rows = transitions(50_000, 1)
    assert ((train_rows[2][:, 0] - train_rows[0][:, 0]).abs() > math.pi).sum() > 200
    model.add(*train_rows)
    state, action, next_state, _ = transitions(20_000, 2)
    predicted, _ = model(state, action)
    error = (predicted[:, 0] - next_state[:, 0]).abs()
    near = state[:, 0].abs() > math.pi - 0.3
    assert error[near].mean() < 1e-4 and error[~near].mean() < 1e-4, (error[near].mean(), error[~near].mean())
    assert (predicted[:, 0] >= -math.pi).all() and (predicted[:, 0] < math.pi).all()


def test_an_ensemble_member_sample_is_one_members_prediction():
    model = EnsembleDynamics(3, 1, ensemble=4, hidden=(8,))
    z, u = torch.randn(50, 3), torch.randn(50, 1)
    members = model.members(z, u) * model.target_norm.std + model.target_norm.mean
    torch.manual_seed(3)
    sampled, _ = model(z, u, sample=True)
    torch.manual_seed(3)
    pick = torch.randint(4, (50,))
    assert torch.allclose(sampled, z + members[pick, torch.arange(50), :3], atol=1e-6)
    mean, reward = model(z, u)
    assert torch.allclose(mean, z + members.mean(0)[:, :3], atol=1e-6) and reward.shape == (50, 1)


@pytest.mark.slow
def test_imagined_transitions_from_the_exact_model_give_the_updates_of_real_ones():
    """With sigma = 0 the acting policy is the actor, so transitions imagined from model=exact at
    the replayed observations are the real ones: the same DDPG update (parameters equal)."""
    cfg = compose_config(
        [
            *DDPG_ON_TORCH_PENDULUM,
            "model=exact",
            "model.dyna_ratio=1.0",
            "algo.exploration.start=0",
            "algo.exploration.end=0",
            "algo.exploration.random_prob=0",
        ]
    )
    parts = build_parts(cfg, env_seed=0)
    algorithm = parts.algorithm
    with torch.no_grad():
        rollout = parts.env.rollout(16, algorithm.acting_policy)
    real = algorithm.transitions(rollout)
    imagined = algorithm.dyna.imagine(real, real.shape[0])
    for key in ("observation", "action", ("next", "observation"), ("next", "reward")):
        assert torch.allclose(imagined.get(key), real.get(key), atol=1e-5), key
    assert not imagined.get(("next", "terminated")).any()

    with_model, without = algorithm, copy.deepcopy(algorithm)
    without.dyna = None
    with_model.update(with_model.prepare(real.clone()))
    without.update(without.prepare(real.clone()))
    for (name, a), (_, b) in zip(
        with_model.loss.named_parameters(), without.loss.named_parameters(), strict=True
    ):
        assert torch.allclose(a, b, atol=1e-5), name


@pytest.mark.slow
def test_a_run_with_a_learned_model_logs_its_error_and_resumes_exactly(tmp_path, monkeypatch):
    """Killed at its second checkpoint (step 512, the first at 256 kept), the resumed run equals
    the whole one: the model, its statistics, its optimizer and its step count are checkpointed."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rltorch.training import checkpoint as ckpt

    overrides = [
        *DDPG_ON_TORCH_PENDULUM,
        "model=mlp_ensemble",
        "model.hidden=[32,32]",
        "model.ensemble=2",
        "eval.every=256",
        "eval.episodes=4",
        "checkpoint.every=256",
        "logger.tensorboard=true",
        "logger.scalars_every=128",
    ]
    whole = train(compose_config([*overrides, "train.total_steps=512"]), tmp_path / "whole")
    events = EventAccumulator(str(tmp_path / "whole" / "tensorboard"))
    events.Reload()
    rmse = [e.value for e in events.Scalars("model/observation_rmse")]
    assert rmse and all(0 < value < 10 for value in rmse)
    assert "losses/loss_model" in events.Tags()["scalars"]
    assert [e.value for e in events.Scalars("model/imagined_share")][-1] == 0.5

    save, calls = ckpt.save_checkpoint, []

    def dies_on_the_second(path, state):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return save(path, state)

    monkeypatch.setattr(ckpt, "save_checkpoint", dies_on_the_second)
    cfg = compose_config([*overrides, "train.total_steps=512"])
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "resumed")
    monkeypatch.setattr(ckpt, "save_checkpoint", save)
    resumed = train(cfg, tmp_path / "resumed", resume=True)

    def values(summary):
        return [(h["env_steps"], h["return_mean"]) for h in summary["eval_history"]]

    assert values(resumed) == values(whole) and resumed["segments"] == 2


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["model=mlp_ensemble"],
            r"model=mlp_ensemble needs a continuous-action replay learner .* algo=approx_q",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "model=exact"],
            r"model=exact needs an env that declares its dynamics .* 'gym_pendulum' does not",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "env=cartpole", "model=mlp_ensemble"],
            r"env 'cartpole' terminates",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "model=mlp_ensemble", "model.dyna_ratio=-0.1"],
            r"model.dyna_ratio must be in \[0, 1\], got -0.1",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "model=mlp_ensemble", "model.hidden=[0]"],
            r"model.hidden must be >= 1, got 0",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "env=cartpole", "model=local_linear"],
            r"env 'cartpole' terminates",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "model=local_linear", "model.ridge=0"],
            r"model.ridge must be > 0, got 0",
        ),
        (
            ["experiment=pendulum_actor_critic_replay", "model=mlp_ensemble", "model.name=gp"],
            r"model.name='gp' is not one of \['mlp_ensemble', 'local_linear', 'exact'\]",
        ),
    ],
)
def test_a_model_where_it_cannot_work_is_one_clear_error(tmp_path, overrides, message):
    with pytest.raises(ConfigError, match=message):
        train(compose_config([*overrides, "logger=quiet"]), tmp_path / "run")
    assert not (tmp_path / "run").exists()
