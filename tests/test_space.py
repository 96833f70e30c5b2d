"""env=space (rltorch.envs.SpaceEnv) against independent computations: Kepler's circular orbit, a
straight fall into a planet, the goal and map tests, the action grid, batching and snapshots."""

from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

from rltorch.envs import make_env
from rltorch.envs.build import build_env, env_info
from rltorch.envs.space import LAYOUTS, SpaceEnv, parse_layout
from rltorch.errors import ConfigError

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

ONE_PLANET = {
    "half_width": 10.0,
    "planets": [{"x": 0.0, "y": 0.0, "radius": 1.0, "mu": 1.0}],
    "start": {"low": [-9.0, -1.0], "high": [-8.0, 1.0]},
    "goal": {"low": [7.0, -1.0], "high": [8.0, 1.0], "radius": 1.0},
}


def one_planet(**kwargs) -> SpaceEnv:
    return SpaceEnv(layout=ONE_PLANET, dtype=torch.float64, seed=0, **kwargs)


def state(x, y, vx, vy, heading=0.0, goal=(8.0, 0.0)) -> torch.Tensor:
    return torch.tensor([x, y, vx, vy, heading, *goal], dtype=torch.float64)


def coast(env: SpaceEnv, x: torch.Tensor, steps: int) -> torch.Tensor:
    """The states x_0..x_steps under zero thrust and zero turn."""
    states, zero = [x], torch.zeros(2, dtype=torch.float64)
    for _ in range(steps):
        x = env.dynamics(x, zero)[0]
        states.append(x)
    return torch.stack(states)


def test_a_circular_orbit_keeps_kepler_period_radius_and_energy():
    """r = 3, mu = 1: v = sqrt(mu / r), period T = 2 pi sqrt(r^3 / mu) = 32.65, E = -mu / (2 r).
    Zero-thrust energy drift of RK4 (dt 0.1, 4 substeps) over one orbit, in float64: < 1e-9 relative."""
    env, r = one_planet(), 3.0
    speed, period = math.sqrt(1.0 / r), 2 * math.pi * math.sqrt(r**3)
    steps = round(period / env.dt)
    orbit = coast(env, state(r, 0.0, 0.0, speed), steps)
    radius = orbit[:, :2].norm(dim=-1)
    assert float((radius - r).abs().max()) < 1e-7
    energy = env.energy(orbit)
    drift = float(((energy - energy[0]) / energy[0]).abs().max())
    assert abs(float(energy[0]) + 1.0 / (2 * r)) < 1e-12
    assert drift < 1e-9, f"zero-thrust energy drift {drift:.2e} over one orbit"
    angle = torch.atan2(orbit[:, 1], orbit[:, 0])
    closing = (period - steps * env.dt) * speed / r  # the orbit's angle left to go after `steps` steps
    assert abs(float(angle[-1]) + closing) < 1e-6


def test_energy_drift_of_an_eccentric_orbit_is_reported():
    """An ellipse (r_p = 2, r_a = 6, mu = 1: v_p = sqrt(2 mu r_a / (r_p (r_p + r_a)))) over one period of
    2 pi sqrt(a^3 / mu): the relative drift of E = -mu / (2 a) stays below 1e-8 (float64; measured 1.1e-10, float32 round-off about 2e-6)."""
    env, rp, ra = one_planet(), 2.0, 6.0
    a = (rp + ra) / 2
    vp = math.sqrt(2 * ra / (rp * (rp + ra)))
    steps = round(2 * math.pi * math.sqrt(a**3) / env.dt)
    energy = env.energy(coast(env, state(rp, 0.0, 0.0, vp), steps))
    drift = float(((energy - energy[0]) / energy[0]).abs().max())
    print(f"zero-thrust relative energy drift over one eccentric orbit ({steps} steps): {drift:.2e}")
    assert abs(float(energy[0]) + 1 / (2 * a)) < 1e-12 and drift < 1e-8


def test_a_straight_fall_crashes_at_the_radius_with_the_free_fall_time():
    """From rest at r0 = 4 (mu = 1, R = 1) the fall to r = R takes t = sqrt(r0^3 / (2 mu)) (arccos(sqrt(x))
    + sqrt(x (1 - x))), x = R / r0 (radial Kepler problem); the env terminates on that step, with the penalty."""
    env = one_planet(crash_penalty=10.0, progress=0.0, fuel_cost=0.0)
    r0, x = 4.0, 0.25
    fall = math.sqrt(r0**3 / 2) * (math.acos(math.sqrt(x)) + math.sqrt(x * (1 - x)))
    current, zero = state(-r0, 0.0, 0.0, 0.0).unsqueeze(0), torch.zeros(1, 2, dtype=torch.float64)
    step = 0
    while step < 200 and not bool(env.is_terminal(current)):
        current, reward = env.dynamics(current, zero)
        step += 1
    assert bool(env.crashed(current)) and not bool(env.success(current))
    assert float(current[0, :2].norm()) <= 1.0 < float(current[0, :2].norm()) + 0.3
    assert (step - 1) * env.dt < fall <= step * env.dt
    assert float(reward) == -10.0


def test_the_goal_the_map_edge_and_their_rewards():
    env = one_planet(progress=1.0, fuel_cost=2.0, goal_reward=10.0, crash_penalty=5.0)
    start = state(7.5, 0.0, 0.5, 0.0, goal=(8.55, 0.0))
    after, reward = env.dynamics(start.unsqueeze(0), torch.tensor([[0.4, 0.0]], dtype=torch.float64))
    gained = 1.05 - float((after[0, 5:7] - after[0, :2]).norm())
    assert bool(env.at_goal(after)) and bool(env.success(after)) and bool(env.is_terminal(after))
    assert float(reward) == pytest.approx(gained - 2.0 * 0.4 * env.dt + 10.0, abs=1e-12)
    edge, reward = env.dynamics(
        state(9.99, 5.0, 1.0, 0.0).unsqueeze(0), torch.zeros(1, 2, dtype=torch.float64)
    )
    assert bool(env.left_map(edge)) and bool(env.is_terminal(edge)) and not bool(env.success(edge))
    assert float(reward) < -4.0
    stopping = one_planet(goal_speed=0.1)
    assert not bool(stopping.at_goal(state(8.0, 0.0, 0.5, 0.0)))
    assert bool(stopping.at_goal(state(8.0, 0.0, 0.05, 0.0)))


def test_thrust_along_the_heading_and_an_exact_turn():
    """Far from any planet (mu = 0), thrust a along psi for dt gives dv = a dt (cos, sin) of the heading
    integrated over the step: a (sin(psi + w dt) - sin psi, cos psi - cos(psi + w dt)) / w."""
    layout = {**ONE_PLANET, "planets": [{"x": 0.0, "y": 0.0, "radius": 1.0, "mu": 0.0}]}
    env = SpaceEnv(layout=layout, dtype=torch.float64)
    psi, w, a, dt = 0.3, 2.0, 0.5, env.dt
    after, _ = env.dynamics(
        state(-5.0, 5.0, 0.0, 0.0, psi).unsqueeze(0), torch.tensor([[a, w]], dtype=torch.float64)
    )
    dv = (
        torch.tensor([math.sin(psi + w * dt) - math.sin(psi), math.cos(psi) - math.cos(psi + w * dt)]) * a / w
    )
    torch.testing.assert_close(after[0, 2:4], dv.double(), atol=1e-9, rtol=0)
    assert float(after[0, 4]) == pytest.approx(psi + w * dt, abs=1e-12)


def test_the_discretised_action_set_is_the_grid_of_thrust_and_turn():
    cfg = OmegaConf.create(
        {"name": "space", "num_envs": 2, "max_steps": None, "num_actions": 3, "kwargs": {}}
    )
    env = build_env(cfg, seed=0)
    info = env_info(cfg, env)
    expected = torch.cartesian_prod(torch.tensor([0.0, 0.25, 0.5]), torch.tensor([-math.pi, 0.0, math.pi]))
    assert info.num_actions == 9 and info.action_values.shape == (9, 2)
    torch.testing.assert_close(info.action_values.float(), expected)
    start = env.reset()
    start["action"] = torch.tensor([8, 3])
    after = env.step(start)["next"]
    assert after["observation"].shape == (2, 8) and bool((after["step_count"] == 1).all())


def test_batched_steps_equal_per_copy_steps():
    batched = make_env("space", batch_size=5, seed=3, dtype="float64")
    start = batched.reset()
    torch.manual_seed(0)
    start["action"] = batched.full_action_spec["action"].rand()
    after = batched.step(start.clone())["next"]
    for i in range(5):
        x, r = batched.dynamics(start["state"][i], start["action"][i])
        torch.testing.assert_close(x, after["state"][i], atol=1e-12, rtol=0)
        torch.testing.assert_close(r, after["reward"][i], atol=1e-12, rtol=0)


def test_snapshot_restores_the_start_goal_draws():
    env = make_env("space", batch_size=4, seed=1)
    env.reset()
    snapshot = env.snapshot()
    first = env.reset()["state"]
    env.load_snapshot(snapshot)
    torch.testing.assert_close(env.reset()["state"], first, atol=0, rtol=0)


def test_starts_and_goals_follow_their_distributions_and_the_straight_line_hits_a_planet():
    env = make_env("space", batch_size=4000, seed=0)
    x = env.reset()["state"]
    layout = parse_layout("three_planets")
    for (low, high), cols in (
        ((layout.start_low, layout.start_high), [0, 1]),
        ((layout.goal_low, layout.goal_high), [5, 6]),
    ):
        values = x[:, cols]
        assert bool((values >= torch.tensor(low)).all() and (values <= torch.tensor(high)).all())
        torch.testing.assert_close(
            values.mean(0), (torch.tensor(low) + torch.tensor(high)) / 2, atol=0.05, rtol=0
        )
    assert float(x[:, 4].std()) == pytest.approx(2 * math.pi / math.sqrt(12), abs=0.05)
    assert bool((x[:, 2:4] == 0).all())
    p, g = x[:, :2].double(), x[:, 5:7].double()
    centre = torch.tensor([0.0, 0.0], dtype=torch.float64)
    t = (((centre - p) * (g - p)).sum(-1) / (g - p).square().sum(-1)).clamp(0, 1)
    gap = (p + t.unsqueeze(-1) * (g - p) - centre).norm(dim=-1)
    assert bool((gap < LAYOUTS["three_planets"]["planets"][0]["radius"]).all())


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"layout": "two_moons"}, "layout="),
        (
            {"layout": {**ONE_PLANET, "planets": [{"x": 0, "y": 0, "radius": -1, "mu": 1}]}},
            r"layout.planets\[0\].radius",
        ),
        ({"layout": {**ONE_PLANET, "start": {"low": [-1, -1], "high": [1, 1]}}}, "layout.start"),
        ({"layout": {**ONE_PLANET, "goal": {"low": [9.5, 0], "high": [9.5, 0], "radius": 1}}}, "layout.goal"),
        (
            {"layout": {**ONE_PLANET, "planets": [{"x": 0, "y": 0, "radius": 1, "mass": 1}]}},
            r"layout.planets\[0\]",
        ),
        ({"dt": 0.0}, "dt"),
        ({"substeps": 0}, "substeps"),
        ({"max_thrust": float("nan")}, "max_thrust"),
        ({"goal_speed": -1.0}, "goal_speed"),
    ],
)
def test_bad_layouts_and_parameters_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        SpaceEnv(**kwargs)


def test_out_of_range_and_non_finite_actions_are_one_error():
    env = make_env("space", batch_size=2, seed=0)
    start = env.reset()
    for bad in ([[0.6, 0.0], [0.1, 0.0]], [[-0.1, 0.0], [0.1, 0.0]], [[float("nan"), 0.0], [0.1, 0.0]]):
        start["action"] = torch.tensor(bad)
        with pytest.raises(ConfigError, match="action"):
            env.step(start.clone())


def test_frames_show_the_planets_the_goal_and_the_craft():
    env = make_env("space", batch_size=1, seed=0, render_size=64)
    env.reset()
    frame = env.render_frames()[0]
    assert frame.shape == (64, 64, 3)
    assert tuple(frame[32, 32]) == (150, 130, 110)
    video = env.render(env.reset()["state"].repeat(3, 1), size=48)
    assert video.shape == (3, 3, 48, 48) and video.dtype.name == "uint8"
