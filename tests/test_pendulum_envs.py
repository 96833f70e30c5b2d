"""Batched torch pendulums: equal to Gymnasium's Pendulum-v1; the deck-000 DC-motor physics."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from rltorch.envs.pendulum import DCMotorPendulumEnv, TorchPendulumEnv, angle_normalize
from rltorch.errors import ConfigError

N_STATES = 64


def wrapped_gap(a, b):
    """|a - b| for angles, modulo 2 pi."""
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


def random_states(rng, n, speed=8.0):
    return np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-speed, speed, n)], -1)


def gym_step_all(gym_env, states, actions):
    """Steps Gymnasium's Pendulum-v1 from each (state, action); returns obs, reward, state."""
    obs, rewards, next_states = [], [], []
    for state, action in zip(states, actions):
        gym_env.state = np.array(state, dtype=np.float64)
        o, r, terminated, truncated, _ = gym_env.step(action)
        assert not terminated and not truncated
        obs.append(o)
        rewards.append(r)
        next_states.append(gym_env.state.copy())
    return np.stack(obs), np.array(rewards), np.stack(next_states)


@pytest.fixture(scope="module")
def gym_pendulum():
    env = gym.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    return env


# ---------------------------------------------------------------------------- TorchPendulumEnv


def test_matches_gymnasium_step_by_step_float32(gym_pendulum):
    """float32 env vs Gymnasium (float64 physics), resynchronised from Gymnasium's state each step.

    float32 round-off grows through the chaotic dynamics past 1e-5 after ~15 free-running steps,
    so each step starts both envs from Gymnasium's state, theta wrapped to [-pi, pi) (as this env
    stores it; Gymnasium's theta drifts to ~100 rad, where a float32 ulp is 8e-6) and rounded
    to float32.
    """
    rng = np.random.default_rng(0)
    env = TorchPendulumEnv(N_STATES, seed=0)
    states = random_states(rng, N_STATES)
    for _ in range(300):
        states[:, 0] = (states[:, 0] + np.pi) % (2 * np.pi) - np.pi
        states = states.astype(np.float32).astype(np.float64)
        actions = rng.uniform(-3, 3, (N_STATES, 1)).astype(np.float32)
        gym_obs, gym_rewards, gym_next = gym_step_all(gym_pendulum, states, actions)
        td = TensorDict(
            state=torch.tensor(states, dtype=torch.float32),
            step_count=torch.zeros(N_STATES, 1, dtype=torch.int64),
            action=torch.from_numpy(actions),
            batch_size=[N_STATES],
        )
        out = env.step(td)["next"]
        np.testing.assert_allclose(out["observation"].numpy(), gym_obs, rtol=0, atol=1e-5)
        np.testing.assert_allclose(out["reward"].numpy()[:, 0], gym_rewards, rtol=0, atol=1e-5)
        assert wrapped_gap(out["state"][:, 0].numpy(), gym_next[:, 0]).max() < 1e-5
        np.testing.assert_allclose(out["state"][:, 1].numpy(), gym_next[:, 1], rtol=0, atol=1e-5)
        states = gym_next


def test_matches_gymnasium_free_running_float64(gym_pendulum):
    """float64 env and Gymnasium stepped side by side for a whole 200-step episode, no resync."""
    rng = np.random.default_rng(1)
    env = TorchPendulumEnv(N_STATES, dtype=torch.float64, seed=0)
    states = random_states(rng, N_STATES)
    td = env.reset(TensorDict(state=torch.tensor(states), batch_size=[N_STATES]), set_state=True)
    for _ in range(200):
        actions = rng.uniform(-3, 3, (N_STATES, 1))
        gym_obs, gym_rewards, states = gym_step_all(gym_pendulum, states, actions)
        td["action"] = torch.from_numpy(actions)
        td = env.step(td)
        nxt = td["next"]
        np.testing.assert_allclose(nxt["observation"].numpy(), gym_obs, rtol=0, atol=1e-6)
        np.testing.assert_allclose(nxt["reward"].numpy()[:, 0], gym_rewards, rtol=0, atol=1e-8)
        assert wrapped_gap(nxt["state"][:, 0].numpy(), states[:, 0]).max() < 1e-8
        td = step_mdp(td)
    assert td["step_count"].eq(200).all()


def test_action_is_clipped_like_gymnasium(gym_pendulum):
    env = TorchPendulumEnv(3, dtype=torch.float64)
    state = torch.tensor([[0.5, 1.0]] * 3, dtype=torch.float64)
    action = torch.tensor([[2.0], [5.0], [-7.0]], dtype=torch.float64)
    next_state, reward = env.dynamics(state, action)
    torch.testing.assert_close(next_state[0], next_state[1])
    torch.testing.assert_close(reward[0], reward[1])
    _, gym_rewards, gym_next = gym_step_all(gym_pendulum, state.numpy(), action.numpy())
    np.testing.assert_allclose(next_state.numpy(), gym_next, atol=1e-12)
    np.testing.assert_allclose(reward.numpy()[:, 0], gym_rewards, atol=1e-12)


def test_truncates_at_exactly_200_steps():
    env = TorchPendulumEnv(4, seed=0)
    rollout = env.rollout(450, break_when_any_done=False)
    done = rollout["next", "done"][..., 0]
    truncated_at = done[0].nonzero()[:, 0].tolist()
    assert truncated_at == [199, 399]
    assert done.all(0).tolist() == done.any(0).tolist()
    torch.testing.assert_close(rollout["next", "truncated"], rollout["next", "done"])
    assert not rollout["next", "terminated"].any()
    assert rollout["step_count"][0, :, 0].tolist() == [*range(200), *range(200), *range(50)]
    assert env.rollout(1000).shape == (4, 200)


def test_partial_reset_honours_the_reset_mask():
    env = TorchPendulumEnv(6, seed=0)
    td = env.reset()
    for _ in range(3):
        td = step_mdp(env.rand_step(td))
    before = td.clone()
    mask = torch.tensor([True, False, True, False, False, False]).unsqueeze(-1)
    td["_reset"] = mask
    td = env.reset(td, set_state=False)
    keep = ~mask[:, 0]
    torch.testing.assert_close(td["state"][keep], before["state"][keep])
    assert td["step_count"][:, 0].tolist() == [0, 3, 0, 3, 3, 3]
    assert not torch.equal(td["state"][~keep], before["state"][~keep])
    torch.testing.assert_close(td["observation"], env.observation_from_state(td["state"]))


def test_auto_reset_resets_only_finished_copies():
    """The Collector path (step_and_maybe_reset) resets only copies whose episode ended."""
    env = TorchPendulumEnv(4, max_steps=10, seed=0)
    td = env.reset()
    for _ in range(4):
        td = step_mdp(env.rand_step(td))
    td["_reset"] = torch.tensor([[True], [True], [False], [False]])
    td = env.reset(td, set_state=False)
    counts = []
    for _ in range(12):
        _, td = env.step_and_maybe_reset(env.rand_action(td))
        counts.append(td["step_count"][:, 0].tolist())
    assert counts[5] == [6, 6, 0, 0]
    assert counts[9] == [0, 0, 4, 4]


def test_reset_with_state_sets_those_states():
    env = TorchPendulumEnv(2, seed=0)
    states = torch.tensor([[3.0, -0.5], [-1.0, 7.0]])
    td = env.reset(TensorDict(state=states, batch_size=[2]), set_state=True)
    torch.testing.assert_close(td["state"], states)
    torch.testing.assert_close(td["observation"][:, 2], states[:, 1])
    with pytest.warns(FutureWarning):
        td = env.reset(TensorDict(state=states, batch_size=[2]))
    torch.testing.assert_close(td["state"], states)
    td = env.reset(TensorDict(state=states, batch_size=[2]), set_state=False)
    assert not torch.equal(td["state"], states)


@pytest.mark.parametrize("env_cls", [TorchPendulumEnv, DCMotorPendulumEnv])
@pytest.mark.parametrize("batch_size", [(), 5, (2, 3)])
def test_check_env_specs(env_cls, batch_size):
    check_env_specs(env_cls(batch_size, seed=0))


@pytest.mark.parametrize("env_cls", [TorchPendulumEnv, DCMotorPendulumEnv])
def test_check_env_specs_float64_random_start(env_cls):
    kwargs = {"random_start": True} if env_cls is DCMotorPendulumEnv else {}
    check_env_specs(env_cls(7, dtype="float64", seed=0, **kwargs))


@pytest.mark.parametrize("env_cls", [TorchPendulumEnv, DCMotorPendulumEnv])
def test_seeding_is_reproducible(env_cls):
    kwargs = {"random_start": True} if env_cls is DCMotorPendulumEnv else {}

    def policy(td):
        return td.set("action", -td["state"][..., :1])

    env = env_cls(16, seed=0, **kwargs)
    env.set_seed(7)
    first = env.rollout(30, policy)
    env.set_seed(7)
    second = env.rollout(30, policy)
    third = env_cls(16, seed=7, **kwargs).rollout(30, policy)
    assert (first == second).all() and (first == third).all()
    env.set_seed(8)
    assert not torch.equal(env.reset()["state"], first["state"][:, 0])


def test_4096_copies_step_in_one_call():
    env = TorchPendulumEnv(4096, seed=0)
    td = env.rand_step(env.reset())
    assert td["next", "observation"].shape == (4096, 3)
    assert td["next", "reward"].shape == (4096, 1)
    assert td["next", "done"].shape == (4096, 1)
    expected_state, expected_reward = env.dynamics(td["state"], td["action"])
    torch.testing.assert_close(td["next", "state"], expected_state)
    torch.testing.assert_close(td["next", "reward"], expected_reward)


def test_reset_distribution_matches_gymnasium_bounds():
    state = TorchPendulumEnv(4096, seed=0).reset()["state"]
    theta, thetadot = state[:, 0], state[:, 1]
    assert theta.min() >= -math.pi and theta.max() <= math.pi
    assert thetadot.min() >= -1 and thetadot.max() <= 1
    assert theta.min() < -0.99 * math.pi and theta.max() > 0.99 * math.pi
    assert thetadot.min() < -0.99 and thetadot.max() > 0.99
    assert abs(float(theta.mean())) < 0.1 and abs(float(thetadot.mean())) < 0.05


def test_state_helpers():
    low, high = TorchPendulumEnv.state_bounds
    torch.testing.assert_close(low, torch.tensor([-math.pi, -8.0]))
    torch.testing.assert_close(high, torch.tensor([math.pi, 8.0]))
    thetas, speeds = torch.linspace(-math.pi, math.pi, 5), torch.linspace(-8, 8, 3)
    grid = torch.stack(torch.meshgrid(thetas, speeds, indexing="ij"), -1)
    obs = TorchPendulumEnv.observation_from_state(grid)
    assert obs.shape == (5, 3, 3)
    torch.testing.assert_close(obs[..., 0], grid[..., 0].cos())
    torch.testing.assert_close(obs[..., 2], grid[..., 1])
    low, high = DCMotorPendulumEnv.state_bounds
    torch.testing.assert_close(high, torch.tensor([math.pi, 15 * math.pi]))
    obs = DCMotorPendulumEnv.observation_from_state(torch.tensor([[3 * math.pi / 2, 1.0]]))
    torch.testing.assert_close(obs, torch.tensor([[-math.pi / 2, 1.0]]))


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: TorchPendulumEnv(0), "batch_size"),
        (lambda: TorchPendulumEnv(max_steps=0), "max_steps"),
        (lambda: TorchPendulumEnv(max_steps=2.5), "max_steps"),
        (lambda: TorchPendulumEnv(dtype=torch.float16), "dtype"),
        (lambda: TorchPendulumEnv(g=float("nan")), "g"),
        (lambda: DCMotorPendulumEnv(max_voltage=0), "max_voltage"),
        (lambda: DCMotorPendulumEnv(dt=-0.005), "dt"),
        (lambda: DCMotorPendulumEnv(substeps=0), "substeps"),
        (lambda: DCMotorPendulumEnv(random_start="yes"), "random_start"),
        (lambda: DCMotorPendulumEnv(max_steps=0), "max_steps"),
        (lambda: DCMotorPendulumEnv(start_spread=[0.2]), "start_spread"),
        (lambda: DCMotorPendulumEnv(start_spread=[0.2, -1.0]), "start_spread"),
        (lambda: DCMotorPendulumEnv(start_spread=[0.2, float("inf")]), "start_spread"),
        (lambda: DCMotorPendulumEnv(start_spread=[0.2, 1.0], random_start=True), "start_spread"),
    ],
)
def test_bad_arguments_raise_config_error(make, field):
    with pytest.raises(ConfigError, match=field):
        make()


# -------------------------------------------------------------------------- DCMotorPendulumEnv


def simulate(env, policy, steps, state=None):
    """Runs env.dynamics under ``policy(state) -> action``; returns the [steps, *B, 2] states."""
    if state is None:
        state = env.reset()["state"]
    states = []
    for _ in range(steps):
        state, _ = env.dynamics(state, policy(state))
        states.append(state)
    return torch.stack(states)


def reference_step(state, u, dt=0.005, substeps=100):
    """Independent float64 numpy RK4 of the deck-000 model with ``substeps`` substeps."""
    m, l, J, b, K, R, g = 0.055, 0.042, 1.91e-4, 3e-6, 0.0536, 9.5, 9.81

    def f(x):
        return np.stack([x[1], (m * g * l * np.sin(x[0]) - (b + K**2 / R) * x[1] + K / R * u) / J])

    x = np.asarray(state, dtype=np.float64).T
    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x.T


def test_dc_motor_rk4_step_matches_fine_reference():
    rng = np.random.default_rng(0)
    states = random_states(rng, 256, speed=40.0)
    u = rng.uniform(-3, 3, 256)
    expected = reference_step(states, u)
    for dtype, tol in [(torch.float64, (1e-7, 1e-6)), (torch.float32, (1e-5, 1e-4))]:
        env = DCMotorPendulumEnv(256, dtype=dtype)
        got, _ = env.dynamics(torch.tensor(states, dtype=dtype), torch.tensor(u[:, None]).to(dtype))
        got = got.double().numpy()
        assert wrapped_gap(got[:, 0], expected[:, 0]).max() < tol[0]
        np.testing.assert_allclose(got[:, 1], expected[:, 1], rtol=0, atol=tol[1])
    fine = DCMotorPendulumEnv(256, dtype=torch.float64, substeps=100)
    got, _ = fine.dynamics(torch.tensor(states), torch.tensor(u[:, None]))
    assert wrapped_gap(got[:, 0].numpy(), expected[:, 0]).max() < 1e-12


def test_dc_motor_reward_uses_pre_step_state_and_clipped_voltage():
    env = DCMotorPendulumEnv(2, dtype=torch.float64)
    state = torch.tensor([[-math.pi, 0.0], [0.5, -4.0]], dtype=torch.float64)
    next_state, reward = env.dynamics(state, torch.tensor([[10.0], [-1.0]], dtype=torch.float64))
    expected = [-(5 * math.pi**2) - 9.0, -(5 * 0.25 + 0.1 * 16.0) - 1.0]
    torch.testing.assert_close(reward[:, 0], torch.tensor(expected, dtype=torch.float64))
    same, _ = env.dynamics(state[:1], torch.tensor([[3.0]], dtype=torch.float64))
    torch.testing.assert_close(next_state[:1], same)


def test_dc_motor_defaults_and_truncation():
    env = DCMotorPendulumEnv(3, seed=0)
    assert env.discount == 0.98 and env.max_steps == 600 and env.dt == 0.005
    td = env.reset()
    torch.testing.assert_close(td["state"], torch.tensor([[-math.pi, 0.0]] * 3))
    torch.testing.assert_close(td["observation"], td["state"])
    rollout = env.rollout(700)
    assert rollout.shape == (3, 600)
    assert rollout["next", "truncated"][:, -1].all() and not rollout["next", "done"][:, :-1].any()
    start = DCMotorPendulumEnv(4096, random_start=True, seed=0).reset()["state"]
    assert start[:, 0].abs().max() <= math.pi and start[:, 1].abs().max() <= 2 * math.pi
    assert start[:, 0].std() > 1.5 and start[:, 1].std() > 3.0


def test_dc_motor_stays_at_the_bottom_with_zero_voltage():
    env = DCMotorPendulumEnv(1)
    states = simulate(env, torch.zeros_like, 600)[..., 0, :]
    assert wrapped_gap(states[:, 0].numpy(), np.pi).max() < 1e-5
    assert states[:, 1].abs().max() < 1e-4


def test_dc_motor_friction_only_removes_energy():
    """u = 0: the energy 1/2 J thetadot^2 + m g l cos(theta) never increases."""
    env = DCMotorPendulumEnv(2, dtype=torch.float64)
    start = torch.tensor([[math.pi - 1.0, 0.0], [-math.pi, 10.0]], dtype=torch.float64)
    states = simulate(env, torch.zeros_like, 1000, start)
    energy = 0.5 * env.J * states[..., 1] ** 2 + env.m * env.g * env.l * states[..., 0].cos()
    assert (energy.diff(dim=0) <= 1e-12).all()
    assert (energy[-1] < energy[0] - 0.5 * (energy[0] + env.m * env.g * env.l)).all()


def test_dc_motor_constant_3v_cannot_swing_up():
    """Constant +3 V from hanging down swings up to |theta| = 1.40 rad only, then settles.

    The steady state solves m g l sin(theta) + (K / R) 3 V = 0 on the hanging side:
    theta* = -(pi - asin(3 K / (R m g l))) = -2.298 rad. The first swing peaks at 1.40 rad, above
    the horizontal (pi / 2) but far from upright: the swing-up must pump energy.
    """
    env = DCMotorPendulumEnv(1, dtype=torch.float64)
    states = simulate(env, lambda s: torch.full_like(s[..., :1], 3.0), 2000)[:, 0]
    peak = states[:, 0].abs().min()
    assert 1.35 < peak < math.pi / 2
    steady = -(math.pi - math.asin(3 * env.K / (env.R * env.m * env.g * env.l)))
    assert abs(steady + 2.298) < 1e-3
    assert abs(float(states[-1, 0]) - steady) < 1e-3 and abs(float(states[-1, 1])) < 1e-2
    assert states[-200:, 0].sub(steady).abs().max() < 2e-3


def test_dc_motor_constant_3v_would_swing_up_without_back_emf():
    """It is the back-EMF damping K^2 / R that stops a constant 3 V from swinging it up.

    Without damping, energy (K / R) 3 V * pi gained over half a turn exceeds the 2 m g l needed.
    """

    class Undamped(DCMotorPendulumEnv):
        def acceleration(self, theta, thetadot, u):
            return (self.m * self.g * self.l * theta.sin() + self.K / self.R * u) / self.J

    env = Undamped(1, dtype=torch.float64)
    assert 3 * env.K / env.R * math.pi > 2 * env.m * env.g * env.l
    states = simulate(env, lambda s: torch.full_like(s[..., :1], 3.0), 400)[:, 0]
    assert states[:, 0].abs().min() < 0.05


def test_dc_motor_energy_pumping_swings_up():
    """Bang-bang u = 3 sign(thetadot) (u = 3 at thetadot = 0) reaches |theta| < 0.5 in 0.66 s."""
    env = DCMotorPendulumEnv(1)

    def pump(state):
        u = torch.where(state[..., 1:] >= 0, 3.0, -3.0)
        return torch.where(state[..., :1].abs() < 0.5, torch.zeros_like(u), u)

    states = simulate(env, pump, 600)[:, 0]
    near_upright = (states[:, 0].abs() < 0.5).nonzero()
    assert len(near_upright) > 0
    reach_time = (int(near_upright[0]) + 1) * env.dt
    assert reach_time < 1.0


def test_dc_motor_partial_reset_and_batched_step():
    env = DCMotorPendulumEnv(8, seed=0)
    td = env.reset()
    td["action"] = torch.full((8, 1), 3.0)
    td = step_mdp(env.step(td))
    td["_reset"] = (torch.arange(8) % 2 == 0).unsqueeze(-1)
    td = env.reset(td, set_state=False)
    assert td["step_count"][:, 0].tolist() == [0, 1] * 4
    torch.testing.assert_close(td["state"][0::2], torch.tensor([[-math.pi, 0.0]] * 4))
    assert (td["state"][1::2, 1] > 0).all()
    assert angle_normalize(torch.tensor(math.pi)).item() == pytest.approx(-math.pi)


def test_collector_batches_are_consistent_transitions():
    from torchrl.collectors import Collector

    env = TorchPendulumEnv(4, max_steps=7, seed=0)
    collector = Collector(env, policy=None, frames_per_batch=40, total_frames=80)
    try:
        for batch in collector:
            assert batch.shape == (4, 10)
            counts = batch["step_count"][..., 0]
            done = batch["next", "done"][..., 0]
            assert (done == (counts == 6)).all()
            cont = ~done[:, :-1]
            torch.testing.assert_close(batch["state"][:, 1:][cont], batch["next", "state"][:, :-1][cont])
            assert (counts[:, 1:][done[:, :-1]] == 0).all()
    finally:
        collector.shutdown()


@pytest.mark.parametrize(
    "name", ["pendulum", "dc_motor_pendulum", "cartpole", "cartpole_cascade", "fetch_reach"]
)
def test_a_nan_action_is_one_clear_error(name):
    from rltorch.envs import make_env
    from rltorch.errors import ConfigError

    env = make_env(name, batch_size=3, seed=0)
    td = env.reset()
    action = env.action_spec.zero()
    action[1, 0] = float("nan")
    td["action"] = action
    with pytest.raises(ConfigError, match="action must be finite"):
        env.step(td)
    env.close()


def test_dc_motor_start_spread_draws_near_hanging_down():
    env = DCMotorPendulumEnv(4096, start_spread=[0.2, 1.0], dtype=torch.float64, seed=3)
    state = env.reset()["state"]
    offset = angle_normalize(state[:, 0] - math.pi)
    assert offset.abs().max() <= 0.2 and state[:, 1].abs().max() <= 1.0
    # uniform on the box: the mean |offset| of U(-a, a) is a / 2
    assert offset.abs().mean() == pytest.approx(0.1, abs=0.005)
    assert state[:, 1].abs().mean() == pytest.approx(0.5, abs=0.025)
    assert DCMotorPendulumEnv(2, start_spread=[0.0, 0.0]).reset()["state"].abs()[:, 0].eq(math.pi).all()


def test_dc_motor_is_success_is_the_swing_up_target_set():
    env = DCMotorPendulumEnv(5, dtype=torch.float64)
    states = torch.tensor([[0.05, 0.5], [-0.099, -0.99], [0.101, 0.0], [0.0, 1.01], [math.pi - 0.01, 0.0]])
    td = env.reset(TensorDict({"state": states.double()}, batch_size=[5]), set_state=True)
    assert td["is_success"][:, 0].tolist() == [True, True, False, False, False]
    td["action"] = torch.zeros(5, 1, dtype=torch.float64)
    out = env.step(td)["next"]
    expected = (out["state"][:, 0].abs() < 0.1) & (out["state"][:, 1].abs() < 1.0)
    assert torch.equal(out["is_success"][:, 0], expected)
    assert "is_success" not in TorchPendulumEnv(2).reset()
