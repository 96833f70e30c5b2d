"""The batched torch cart-pole (equal to Gymnasium's CartPole-v1) and the batched PID controller."""

from __future__ import annotations

import io
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from rltorch.control import PID
from rltorch.envs import CartPoleEnv, make_env
from rltorch.errors import ConfigError

# ---------------------------------------------------------------------------- CartPoleEnv


def gym_cartpole():
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    return env


def balancing_action(state) -> int:
    """A crude linear push rule that keeps the pole up (and the cart on the track) for 200+ steps."""
    x, x_dot, theta, theta_dot = state
    return int(theta + 0.3 * theta_dot + 0.02 * x + 0.05 * x_dot > 0)


def gym_trajectories(starts, n_steps, rng, integrator="euler"):
    """Gymnasium's states and terminated flags after each step, and the actions taken (0 / 1).

    Copies 0..n/2-1 push by ``balancing_action`` (long non-terminating runs), the others push at
    random (terminating within tens of steps; Gymnasium keeps integrating after that, with a
    warning, and so do we).
    """
    env = gym_cartpole()
    env.unwrapped.kinematics_integrator = integrator
    states, terminated, actions = [], [], []
    for i, start in enumerate(starts):
        env.reset(seed=i)
        env.unwrapped.state = np.array(start, dtype=np.float64)
        s, t, a = [], [], []
        for _ in range(n_steps):
            action = balancing_action(env.unwrapped.state) if i < len(starts) // 2 else int(rng.integers(2))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, reward, term, trunc, _ = env.step(action)
            assert reward in (0.0, 1.0) and not trunc
            s.append(np.array(env.unwrapped.state, dtype=np.float64))
            t.append(term)
            a.append(action)
        states.append(s)
        terminated.append(t)
        actions.append(a)
    return np.array(states), np.array(terminated), np.array(actions)


@pytest.mark.parametrize("integrator", ["euler", "semi_implicit_euler"])
def test_matches_gymnasium_cartpole_step_by_step(integrator):
    """8 copies, 200 steps of a fixed +-10 N action sequence each, float64, no resync: states to 1e-9."""
    rng = np.random.default_rng(0)
    n = 8
    starts = rng.uniform(-0.05, 0.05, (n, 4))
    gym_integrator = "euler" if integrator == "euler" else "semi-implicit"
    gym_states, gym_terminated, actions = gym_trajectories(starts, 200, rng, gym_integrator)
    # the comparison covers both regimes: upright for 200 steps, and falling then swinging
    assert not gym_terminated[: n // 2].any() and gym_terminated[n // 2 :].any(1).all()
    assert np.abs(gym_states[n // 2 :, :, 2]).max() > 1.0

    env = CartPoleEnv(n, dtype=torch.float64, integrator=integrator, seed=0)
    td = env.reset(TensorDict(state=torch.tensor(starts), batch_size=[n]), set_state=True)
    torch.testing.assert_close(td["observation"], torch.tensor(starts))
    for k in range(200):
        td["action"] = torch.tensor(20.0 * actions[:, k : k + 1] - 10.0, dtype=torch.float64)
        td = env.step(td)
        nxt = td["next"]
        np.testing.assert_allclose(nxt["state"].numpy(), gym_states[:, k], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(nxt["terminated"][:, 0].numpy(), gym_terminated[:, k])
        np.testing.assert_array_equal(nxt["done"][:, 0].numpy(), gym_terminated[:, k])
        assert not nxt["truncated"].any()
        assert nxt["reward"].eq(1.0).all()
        torch.testing.assert_close(nxt["observation"], nxt["state"])
        td = step_mdp(td)
    # the first termination step of each falling copy is Gymnasium's
    first = gym_terminated[n // 2 :].argmax(1)
    assert first.min() >= 5 and first.max() < 100


def test_force_is_continuous_and_clipped():
    """From rest upright, x_dot' = tau * x_acc with the equations written out by hand; |F| clipped at force_max."""
    env = CartPoleEnv(5, dtype=torch.float64)
    state = torch.zeros(5, 4, dtype=torch.float64)
    force = torch.tensor([[-30.0], [-10.0], [2.5], [10.0], [30.0]], dtype=torch.float64)
    next_state, reward = env.dynamics(state, force)
    f = force[:, 0].clamp(-10.0, 10.0)
    temp = f / 1.1
    theta_acc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1))
    x_acc = temp - 0.05 * theta_acc / 1.1
    torch.testing.assert_close(next_state[:, 1], 0.02 * x_acc, rtol=0, atol=1e-15)
    torch.testing.assert_close(next_state[:, 3], 0.02 * theta_acc, rtol=0, atol=1e-15)
    assert next_state[:, [0, 2]].eq(0).all()  # Euler: positions move with the old (zero) velocities
    torch.testing.assert_close(next_state[0], next_state[1])
    torch.testing.assert_close(next_state[3], next_state[4])
    assert reward.eq(1.0).all() and reward.shape == (5, 1)
    small = CartPoleEnv(1, dtype=torch.float64, force_max=2.0)
    torch.testing.assert_close(
        small.dynamics(state[:1], torch.tensor([[5.0]], dtype=torch.float64))[0],
        env.dynamics(state[:1], force[2:3] * 0.8)[0],
    )
    assert (
        env.action_spec.space.high.max().item() == 10.0 and small.action_spec.space.low.min().item() == -2.0
    )


def test_termination_thresholds_and_truncation():
    env = CartPoleEnv(4, dtype=torch.float64, max_steps=5)
    limit = 12 * 2 * math.pi / 360
    states = torch.tensor(
        [
            [2.39, 1.0, 0.0, 0.0],  # x = 2.39 + 0.02 -> 2.41 > 2.4: terminated
            [-2.39, -1.0, 0.0, 0.0],  # the other end of the track
            [0.0, 0.0, limit - 0.001, 0.1],  # theta crosses 12 deg
            [0.0, 0.0, 0.0, 0.0],  # balanced exactly: stays, truncates at step 5
        ],
        dtype=torch.float64,
    )
    td = env.reset(TensorDict(state=states, batch_size=[4]), set_state=True)
    td["action"] = torch.zeros(4, 1, dtype=torch.float64)
    nxt = env.step(td)["next"]
    assert nxt["terminated"][:, 0].tolist() == [True, True, True, False]
    assert nxt["done"][:, 0].tolist() == [True, True, True, False]
    td = env.reset(TensorDict(state=states[3:].expand(4, 4).clone(), batch_size=[4]), set_state=True)
    truncated, terminated = [], []
    for _ in range(7):
        td["action"] = torch.zeros(4, 1, dtype=torch.float64)
        td = step_mdp(env.step(td), exclude_done=False)
        truncated.append(td["truncated"][:, 0].tolist())
        terminated.append(td["terminated"][:, 0].any().item())
        assert td["done"].equal(td["truncated"])
    assert truncated == [[False] * 4] * 4 + [[True] * 4] * 3  # step_count 5 = max_steps
    assert not any(terminated) and td["state"].eq(0).all()
    # theta_threshold is configurable; 0.3 rad terminates with the default 12 deg, not with 0.5 rad
    tilted = torch.tensor([[0.0, 0.0, 0.3, 0.0]], dtype=torch.float64)
    assert CartPoleEnv(dtype=torch.float64).is_terminal(tilted).item()
    assert not CartPoleEnv(dtype=torch.float64, theta_threshold=0.5).is_terminal(tilted).item()


def test_batched_partial_reset():
    env = CartPoleEnv(6, seed=0)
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
    assert td["state"][~keep].abs().max() < 0.05
    torch.testing.assert_close(td["observation"], td["state"])


def test_reset_distribution_seed_and_overrides():
    states = CartPoleEnv(4096, seed=3).reset()["state"]
    assert states.abs().max() < 0.05 and states.min() < -0.049 and states.max() > 0.049
    assert abs(states.mean().item()) < 0.002
    torch.testing.assert_close(CartPoleEnv(4096, seed=3).reset()["state"], states)
    assert not torch.equal(CartPoleEnv(4096, seed=4).reset()["state"], states)
    env = CartPoleEnv(2048, seed=0, reset_low=[-1.0, 0.0, -0.1, 0.0], reset_high=[1.0, 0.0, 0.1, 0.0])
    states = env.reset()["state"]
    assert states[:, [1, 3]].eq(0).all()
    assert states[:, 0].min() < -0.99 and states[:, 0].max() > 0.99 and states[:, 0].abs().max() <= 1.0
    assert states[:, 2].abs().max() <= 0.1


@pytest.mark.parametrize("batch_size", [(), 5, (2, 3)])
def test_check_env_specs(batch_size):
    check_env_specs(CartPoleEnv(batch_size, seed=0))


def test_registered_and_configured():
    from rltorch.envs.build import build_env, env_info
    from rltorch.training import compose_config

    assert isinstance(make_env("cartpole", batch_size=3), CartPoleEnv)
    cfg = compose_config(["env=cartpole"])
    assert cfg.env.name == "cartpole" and cfg.env.num_envs == 16
    env = build_env(cfg.env, seed=0)
    info = env_info(cfg.env, env)
    assert info.num_actions == 2 and info.max_steps == 500
    assert info.action_values[:, 0].tolist() == [-10.0, 10.0]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"force_max": 0.0}, "force_max"),
        ({"force_max": -1.0}, "force_max"),
        ({"reset_high": 3.0}, "reset_low / reset_high"),
        ({"reset_low": [-2.5, 0.0, 0.0, 0.0]}, "reset_low / reset_high"),
        ({"reset_low": 0.1, "reset_high": -0.1}, "reset_low"),
        ({"dtype": "float16"}, "dtype"),
        ({"theta_threshold": 0.0}, "theta_threshold"),
        ({"integrator": "rk4"}, "integrator"),
        ({"max_steps": 0}, "max_steps"),
    ],
)
def test_cartpole_bad_input_is_one_config_error(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        CartPoleEnv(2, **kwargs)


# ---------------------------------------------------------------------------- PID


def first_order_plant(time_constant: float, dt: float):
    """y' = (-y + u) / T under a zero-order hold, discretised exactly: y+ = a y + (1 - a) u, a = e^{-dt/T}."""
    a = math.exp(-dt / time_constant)
    return lambda y, u: a * y + (1.0 - a) * u


def simulate(pid: PID, plant, reference, steps: int, y0=None):
    y = torch.zeros_like(pid.integral) if y0 is None else y0
    ys, us = [], []
    for _ in range(steps):
        u = pid(reference, y)
        y = plant(y, u)
        ys.append(y)
        us.append(u)
    return torch.stack(ys), torch.stack(us)


def test_pi_step_response_has_the_overshoot_and_settling_time_of_its_gains():
    """PI on T y' = -y + u: Y/R = (Kp s + Ki) / (T s^2 + (1 + Kp) s + Ki).

    So wn = sqrt(Ki / T) and zeta = (1 + Kp) / (2 T wn). Two channels, (Kp, Ki) = (0.5, 9) and
    (1, 25) with T = 1: zeta = 0.25, 0.2, wn = 3, 5. The overshoot is checked against the
    second-order formula exp(-zeta pi / sqrt(1 - zeta^2)) (the PI zero at -Ki/Kp raises it by
    1.5-2%) and, tightly, against the exact continuous step response with the zero,
    y(t) = 1 - e^{-s t} (cos wd t + (s - Kp / T) / wd sin wd t), s = zeta wn; the 2% settling time
    against that response and against the envelope estimate 4 / (zeta wn).
    """
    dt, T = 1e-3, 1.0
    kp, ki = torch.tensor([0.5, 1.0], dtype=torch.float64), torch.tensor([9.0, 25.0], dtype=torch.float64)
    pid = PID(kp, ki, 0.0, dt=dt, dim=2, dtype=torch.float64)
    steps = 7000
    ys, _ = simulate(pid, first_order_plant(T, dt), torch.ones(2, dtype=torch.float64), steps)
    t = dt * torch.arange(1, steps + 1, dtype=torch.float64)

    def settling_time(y):
        outside = ((y - 1.0).abs() > 0.02).nonzero()[:, 0]
        return float(t[outside.max() + 1])

    for c in range(2):
        wn = math.sqrt(ki[c] / T)
        zeta = (1.0 + kp[c].item()) / (2.0 * T * wn)
        s, wd = zeta * wn, wn * math.sqrt(1.0 - zeta**2)
        exact = 1.0 - torch.exp(-s * t) * (torch.cos(wd * t) + (s - kp[c] / T) / wd * torch.sin(wd * t))
        overshoot = ys[:, c].max().item() - 1.0
        formula = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
        assert overshoot == pytest.approx(formula, rel=0.03)
        assert overshoot == pytest.approx(exact.max().item() - 1.0, rel=1e-3)
        settle = settling_time(ys[:, c])
        assert settle == pytest.approx(settling_time(exact), abs=5 * dt)
        assert 0.8 < settle / (4.0 / (zeta * wn)) <= 1.0
        assert ys[-1, c].item() == pytest.approx(1.0, abs=0.02)  # integral action: no steady-state error


def test_derivative_on_measurement_gives_no_kick_on_a_reference_step():
    kp, ki, kd, dt = 2.0, 1.0, 0.5, 0.01
    pid = PID(kp, ki, kd, dt=dt, dtype=torch.float64)
    y = torch.tensor([0.3], dtype=torch.float64)
    u0 = pid(torch.zeros(1, dtype=torch.float64), y)
    assert u0.item() == pytest.approx(kp * -0.3 + ki * -0.3 * dt, abs=1e-15)  # first step: D_0 = 0
    u1 = pid(torch.zeros(1, dtype=torch.float64), y)
    u2 = pid(torch.ones(1, dtype=torch.float64), y)  # reference 0 -> 1, measurement unchanged
    # the jump is Kp * 1 + Ki * e dt; derivative on error would add Kd * 1 / dt = 50
    assert (u2 - u1).item() == pytest.approx(kp * 1.0 + ki * 0.7 * dt, abs=1e-12)
    # a measurement change does act through Kd: y 0.3 -> 0.4 subtracts Kd * 0.1 / dt = 5
    u3 = pid(torch.ones(1, dtype=torch.float64), torch.tensor([0.4], dtype=torch.float64))
    assert (u3 - u2).item() == pytest.approx(-kp * 0.1 + ki * 0.6 * dt - kd * 0.1 / dt, abs=1e-12)


def test_anti_windup_bounds_the_integral_under_saturation():
    """Unreachable reference 2 with |u| <= 1 on the first-order plant: u = 1 from the first step.

    Without anti-windup the integral grows as dt sum_k (2 - y_k), y_k = 1 - a^k, i.e.
    dt (K + (1 - a^K) / (1 - a)) after K steps; with clamping it never starts (0 throughout).
    """
    dt, T, K = 0.01, 1.0, 1000
    plant = first_order_plant(T, dt)
    ref = torch.full((1,), 2.0, dtype=torch.float64)
    wind = PID(3.0, 6.0, dt=dt, low=-1.0, high=1.0, anti_windup="none", dtype=torch.float64)
    clamp = PID(3.0, 6.0, dt=dt, low=-1.0, high=1.0, dtype=torch.float64)
    _, u_wind = simulate(wind, plant, ref, K)
    _, u_clamp = simulate(clamp, plant, ref, K)
    assert u_wind.eq(1.0).all() and u_clamp.eq(1.0).all()
    a = math.exp(-dt / T)
    assert wind.integral.item() == pytest.approx(dt * (K + (1 - a**K) / (1 - a)), rel=1e-9)
    assert clamp.integral.item() == 0.0


def test_windup_overshoots_much_more_after_saturation():
    """Reference 0.8 with |u| <= 1: both loops saturate at first; the wound-up one overshoots far more,
    more even than the same gains without output limits."""
    dt, T = 0.01, 1.0
    plant = first_order_plant(T, dt)
    ref = torch.full((1,), 0.8, dtype=torch.float64)
    results = {}
    for name, kwargs in {
        "clamping": dict(low=-1.0, high=1.0),
        "none": dict(low=-1.0, high=1.0, anti_windup="none"),
        "linear": {},
    }.items():
        pid = PID(3.0, 6.0, dt=dt, dtype=torch.float64, **kwargs)
        ys, us = simulate(pid, plant, ref, 1500)
        results[name] = (ys.max().item() - 0.8, us.eq(1.0).sum().item(), ys[-1].item())
    os_clamp, sat_clamp, end_clamp = results["clamping"]
    os_wind, sat_wind, end_wind = results["none"]
    os_linear = results["linear"][0]
    assert sat_clamp > 0 and sat_wind > sat_clamp
    assert os_wind > 5 * os_clamp and os_wind > 2 * os_linear
    assert os_clamp < os_linear
    assert end_clamp == pytest.approx(0.8, abs=1e-6) and end_wind == pytest.approx(0.8, abs=1e-6)


def test_windup_integral_peak_is_bounded_by_clamping():
    dt, T = 0.01, 1.0
    plant = first_order_plant(T, dt)
    ref = torch.full((1,), 0.8, dtype=torch.float64)
    peaks = {}
    for mode in ("clamping", "none"):
        pid = PID(3.0, 6.0, dt=dt, low=-1.0, high=1.0, anti_windup=mode, dtype=torch.float64)
        y, peak = torch.zeros(1, dtype=torch.float64), 0.0
        for _ in range(1500):
            y = plant(y, pid(ref, y))
            peak = max(peak, pid.integral.item())
        peaks[mode] = peak
        assert pid.integral.item() == pytest.approx(0.8 / 6.0, rel=1e-6)  # steady state: Ki I = u = y = 0.8
    assert peaks["clamping"] < 1.1 * 0.8 / 6.0 < 3 * 0.8 / 6.0 < peaks["none"]


def test_batched_copies_are_independent_and_partial_reset():
    gen = torch.Generator().manual_seed(0)
    batch, dim, steps = 3, 2, 30
    refs = torch.randn(steps, batch, dim, generator=gen, dtype=torch.float64)
    meas = torch.randn(steps, batch, dim, generator=gen, dtype=torch.float64)
    config = dict(kp=[1.0, 2.0], ki=[3.0, 0.5], kd=[0.1, 0.0], dt=0.05, low=-1.5, high=[1.0, 2.0], dim=dim)
    batched = PID(batch_size=batch, dtype=torch.float64, **config)
    singles = [PID(dtype=torch.float64, **config) for _ in range(batch)]
    saturated = 0
    for k in range(steps):
        if k == 12:
            batched.reset(torch.tensor([[False], [True], [False]]))
            singles[1].reset()
        u = batched(refs[k], meas[k])
        for i in range(batch):
            torch.testing.assert_close(u[i], singles[i](refs[k, i], meas[k, i]), rtol=0, atol=0)
        saturated += int((u == 2.0).sum() + (u == -1.5).sum())
    assert saturated > 0  # the limits and the anti-windup rule are exercised
    fresh = PID(batch_size=batch, dtype=torch.float64, **config)
    for k in range(steps):
        fresh(refs[k], meas[k])
    assert not torch.equal(fresh.integral[1], batched.integral[1])
    torch.testing.assert_close(fresh.integral[[0, 2]], batched.integral[[0, 2]], rtol=0, atol=0)
    batched.reset()
    assert batched.integral.eq(0).all() and not batched.initialized.any()


def test_state_dict_round_trip_resumes_identically():
    gen = torch.Generator().manual_seed(1)
    refs = torch.randn(40, 4, 1, generator=gen)
    meas = torch.randn(40, 4, 1, generator=gen)
    config = dict(kp=1.5, ki=2.0, kd=0.2, dt=0.02, low=-1.0, high=1.0, batch_size=4)
    pid = PID(**config)
    for k in range(20):
        pid(refs[k], meas[k])
    buffer = io.BytesIO()
    torch.save(pid.state_dict(), buffer)
    assert set(pid.state_dict()) == {"integral", "prev_measurement", "initialized"}
    buffer.seek(0)
    resumed = PID(**config)
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    for k in range(20, 40):
        torch.testing.assert_close(resumed(refs[k], meas[k]), pid(refs[k], meas[k]), rtol=0, atol=0)
    assert resumed.initialized.all()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kp": -1.0}, "kp"),
        ({"ki": -0.1}, "ki"),
        ({"kd": [0.0, -1.0], "dim": 2}, "kd"),
        ({"low": 1.0, "high": 1.0}, "low < high"),
        ({"low": 2.0, "high": -2.0}, "low < high"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.01}, "dt"),
        ({"anti_windup": "backcalc"}, "anti_windup"),
        ({"kp": [1.0, 2.0, 3.0], "dim": 2}, "kp"),
    ],
)
def test_pid_bad_input_is_one_config_error(kwargs, field):
    kwargs = {"dt": 0.01, **kwargs}
    with pytest.raises(ConfigError, match=field):
        PID(**kwargs)


def test_pid_shape_errors():
    pid = PID(1.0, dt=0.1, batch_size=3)
    with pytest.raises(ConfigError, match="measurement"):
        pid(torch.zeros(3, 1), torch.zeros(2, 1))
    with pytest.raises(ConfigError, match="reference"):
        pid(torch.zeros(2, 1), torch.zeros(3, 1))
    with pytest.raises(ConfigError, match="mask"):
        pid.reset(torch.tensor([True, False]))
    assert pid(torch.tensor(1.0), torch.zeros(3, 1)).shape == (3, 1)  # a scalar reference broadcasts
