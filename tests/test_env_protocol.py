"""Every registered env against the capabilities it declares (:mod:`rltorch.envs.spec`): what
``describe_env`` says must be what the built env does."""

from __future__ import annotations

import gc
import math

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv

from rltorch.envs import ENVIRONMENTS, envs_declaring, make_env
from rltorch.envs.spec import ACHIEVED_GOAL, DESIRED_GOAL, EnvCapabilities, describe_env

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

NAMES = sorted(ENVIRONMENTS)
BATCH = 2
RENDER_SIZE = 32
KWARGS = {"gym_pendulum": {"vectorization": "sync"}}  # as conf/env/gym_pendulum.yaml: no worker processes


def build(name: str, **kwargs):
    return make_env(name, batch_size=BATCH, seed=0, **KWARGS.get(name, {}), **kwargs)


@pytest.fixture(params=NAMES)
def name(request) -> str:
    return request.param


@pytest.fixture
def env(name):
    built = build(name)
    yield built
    built.close()


def random_step(env):
    """(the reset tensordict with a random action, the ``next`` tensordict of that step)."""
    torch.manual_seed(0)
    start = env.reset()
    start["action"] = env.full_action_spec["action"].rand()
    return start, env.step(start.clone()).get("next")


def test_describe_env_answers_for_the_base_env_and_builds_fresh_modules(name, env):
    capabilities = describe_env(env)
    assert isinstance(capabilities, EnvCapabilities)
    again = describe_env(TransformedEnv(env))
    assert type(again) is EnvCapabilities and (again.state is None) == (capabilities.state is None)
    if capabilities.state is not None:
        assert again.state.from_observation is not capabilities.state.from_observation
    assert (capabilities.state is not None) == (name in envs_declaring("state"))


def test_an_env_without_capabilities_is_named():
    with pytest.raises(TypeError, match="object declares no capabilities"):
        describe_env(object())
    with pytest.raises(ValueError, match="no field of EnvCapabilities"):
        envs_declaring("colour")


def test_the_state_box_fits_the_observations(env):
    state = describe_env(env).state
    if state is None:
        return
    dims = state.low.numel()
    assert state.low.shape == state.high.shape == (dims,) and bool((state.low < state.high).all())
    assert len(state.names) == dims and all(0 <= i < dims for i in state.periodic)
    observation = env.reset()["observation"]
    x = state.from_observation(observation)
    assert x.shape == (BATCH, dims)
    assert bool(((x >= state.low) & (x <= state.high)).all())
    if state.to_observation is not None:
        torch.testing.assert_close(state.to_observation(x), observation, atol=1e-5, rtol=0)
    if state.render is not None:
        frames = state.render(x)
        assert frames.dtype == np.uint8 and frames.shape[:2] == (BATCH, 3)


def test_the_exact_models_are_the_envs_own_step(env):
    capabilities = describe_env(env)
    start, after = random_step(env)
    if capabilities.mdp is not None:
        assert capabilities.mdp.num_states == int(env.full_observation_spec["state"].space.n)
        assert capabilities.mdp.num_actions == int(env.full_action_spec["action"].space.n)
        assert bool(capabilities.mdp.terminal[after["state"]].eq(after["terminated"].squeeze(-1)).all())
    if capabilities.dynamics is not None:
        next_state, reward = capabilities.dynamics(start["state"], start["action"])
        assert next_state.shape == start["state"].shape and reward.shape == (BATCH, 1)
        torch.testing.assert_close(next_state, after["state"], atol=0, rtol=0)
        torch.testing.assert_close(reward, after["reward"], atol=0, rtol=0)
    if capabilities.is_terminal is not None:
        terminal = capabilities.is_terminal(after["state"])
        assert terminal.shape == (BATCH, 1) and terminal.dtype == torch.bool
        assert bool(terminal.eq(after["terminated"]).all())
    planners_model = capabilities.model
    assert planners_model is None or (capabilities.state is not None and capabilities.is_terminal is None)
    if capabilities.physical_state_names is not None:
        assert len(capabilities.physical_state_names) == start["state"].shape[-1]


def test_goal_rewards_are_the_envs_rewards(env):
    goals = describe_env(env).goals
    keys = env.full_observation_spec.keys()
    if goals is None:
        assert ACHIEVED_GOAL not in keys and DESIRED_GOAL not in keys
        return
    for key in (ACHIEVED_GOAL, DESIRED_GOAL):
        assert env.full_observation_spec[key].shape == (BATCH, goals.dim)
    _, after = random_step(env)
    reward = goals.reward(after[ACHIEVED_GOAL], after[DESIRED_GOAL])
    assert reward.shape == (BATCH, 1)
    torch.testing.assert_close(reward, after["reward"])


def test_time_step_and_episode_length(env):
    capabilities = describe_env(env)
    if capabilities.dt is not None:
        assert math.isfinite(capabilities.dt) and capabilities.dt > 0
    if capabilities.episode_steps is not None:
        assert isinstance(capabilities.episode_steps, int) and capabilities.episode_steps >= 1


def test_a_snapshot_resumes_every_copy_exactly(env):
    """snapshot -> step, reset -> load_snapshot -> the same step and reset give the same tensordicts."""
    if not describe_env(env).can_snapshot:
        assert not hasattr(env, "snapshot") and not hasattr(env, "load_snapshot")
        return
    start = env.reset()
    torch.manual_seed(0)
    start["action"] = env.full_action_spec["action"].rand()

    def step_and_reset():
        return env.step(start.clone()).get("next").clone(), env.reset()

    snapshot = env.snapshot()
    first = step_and_reset()
    env.load_snapshot(snapshot)
    second = step_and_reset()
    for a, b in zip(first, second, strict=True):
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in a.keys(True, True):
            torch.testing.assert_close(a.get(key), b.get(key), atol=0, rtol=0, msg=f"{key} differs")


def rendered_frames(name: str) -> tuple[list[np.ndarray] | None, str]:
    """The frames of a reset env built with ``render_size``, or None and why rendering failed; the
    env is closed and collected here, while EGL is still up (else its contexts fail at exit)."""
    env = build(name, render_size=RENDER_SIZE)
    try:
        env.reset()
        try:
            return [np.array(frame) for frame in env.render_frames()], ""
        except Exception as error:  # no OpenGL context on this machine
            return None, f"{type(error).__name__}: {error}"
    finally:
        env.close()
        del env
        gc.collect()


def test_rendered_frames(name):
    env = build(name)
    try:
        can_render = describe_env(env).can_render
    finally:
        env.close()
    if not can_render:
        assert not hasattr(env, "render_frames")
        return
    frames, failure = rendered_frames(name)
    if frames is None:
        pytest.skip(f"rendering is not available here ({failure})")
    assert len(frames) == BATCH
    for frame in frames:
        assert frame.shape == (RENDER_SIZE, RENDER_SIZE, 3) and frame.dtype == np.uint8
