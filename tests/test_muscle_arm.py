"""env=muscle_arm (rltorch.envs.MuscleArmEnv) against independent computations: Chou & Hannaford's
muscle force by hand, the antagonistic pair's spring, the passive hang under gravity, the energy of the
frictionless links, the kinematics both ways, the hold counter and reward, snapshots, bad input, the
PID reference and a short learning run against a random policy."""

from __future__ import annotations

import math

import pytest
import torch

from rltorch.control import MuscleArmPID
from rltorch.envs import make_env
from rltorch.envs.muscle_arm import MuscleArmEnv, mckibben_force
from rltorch.errors import ConfigError
from rltorch.training import compose_config, train

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

F64 = torch.float64


def arm(**kwargs) -> MuscleArmEnv:
    return MuscleArmEnv(dtype=F64, seed=0, **kwargs)


def state(q1=0.0, q2=0.0, w1=0.0, w2=0.0, pressures=(0.0,) * 4, target=(0.2, -0.4), held=0.0) -> torch.Tensor:
    return torch.tensor([q1, q2, w1, w2, *pressures, *target, held], dtype=F64)


def test_the_muscle_force_is_chou_and_hannafords_model():
    """F = (P b^2 / (4 pi n^2)) (3 L^2 / b^2 - 1) by hand for b = 0.32 m, n = 2.5, P = 5 bar, L = 0.3 m:
    P b^2 / (4 pi n^2) = 5e5 * 0.1024 / 78.5398 = 651.90 N, (3 * 0.09 / 0.1024 - 1) = 1.63672 -> 1066.98 N;
    zero at L = b / sqrt(3) and below (a muscle only pulls); linear in P."""
    force = mckibben_force(torch.tensor(5e5, dtype=F64), torch.tensor(0.3, dtype=F64), 0.32, 2.5)
    assert float(force) == pytest.approx(5e5 * 0.1024 / (4 * math.pi * 6.25) * (0.27 / 0.1024 - 1), rel=1e-12)
    assert float(force) == pytest.approx(1066.98, abs=0.01)
    lengths = torch.tensor([0.32 / math.sqrt(3), 0.15, 0.10], dtype=F64)
    assert torch.equal(
        mckibben_force(torch.tensor(4e5, dtype=F64), lengths, 0.32, 2.5), torch.zeros(3, dtype=F64)
    )
    env = arm()
    half = env.muscle_forces(
        torch.zeros(1, 2, dtype=F64), torch.zeros(1, 2, dtype=F64), torch.full((1, 4), 2.5, dtype=F64)
    )
    torch.testing.assert_close(
        half, torch.full((1, 4), 2.5e5 / (4 * math.pi * 6.25) * (3 * 0.0625 - 0.1024), dtype=F64)
    )


def test_the_force_velocity_factor_resists_lengthening_and_is_clipped():
    env = arm()
    q, p = torch.zeros(1, 2, dtype=F64), torch.full((1, 4), 3.0, dtype=F64)
    still = env.muscle_forces(q, torch.zeros(1, 2, dtype=F64), p)
    moving = env.muscle_forces(q, torch.tensor([[5.0, 0.0]], dtype=F64), p)  # L' = -+0.15 m/s on the shoulder
    torch.testing.assert_close(moving[0, :2], still[0, :2] * torch.tensor([0.85, 1.15], dtype=F64))
    torch.testing.assert_close(moving[0, 2:], still[0, 2:])
    fast = env.muscle_forces(q, torch.tensor([[100.0, 0.0]], dtype=F64), p)
    torch.testing.assert_close(fast[0, :2], still[0, :2] * torch.tensor([0.0, 2.0], dtype=F64))


def test_equal_pressures_on_a_pair_are_a_linear_spring():
    """tau_j = -12 P L0 r_j^2 q_j / (4 pi n^2) (the quadratic force-length law cancels between the pair)."""
    env = arm()
    q = torch.tensor([[0.4, -0.7]], dtype=F64)
    torque = env.joint_torques(q, torch.zeros_like(q), torch.full((1, 4), 4.0, dtype=F64))
    expected = -12 * 4e5 * 0.25 * torch.tensor([0.03**2, 0.025**2], dtype=F64) * q[0] / (4 * math.pi * 6.25)
    torch.testing.assert_close(torque[0], expected)


def test_with_empty_muscles_the_arm_hangs_down_and_settles():
    """From q = (0.6, -0.5) or (-0.3, 1.2) at rest with zero pressure, gravity and joint friction bring the
    arm to q = 0 (hanging straight down) within 5 s: |q| < 0.02 rad, |q'| < 0.05 rad/s; the energy never
    grows."""
    env = arm()
    x = torch.stack([state(0.6, -0.5), state(-0.3, 1.2)])
    zero = torch.zeros(2, 4, dtype=F64)
    energies = [env.energy(x)]
    for _ in range(round(5.0 / env.dt)):
        x = env.dynamics(x, zero)[0]
        energies.append(env.energy(x))
    assert float(x[:, :2].abs().max()) < 0.02 and float(x[:, 2:4].abs().max()) < 0.05, x[:, :4]
    energy = torch.stack(energies)
    assert bool((energy[1:] <= energy[:-1] + 1e-12).all())


def test_frictionless_links_without_muscles_conserve_energy():
    """friction 0, zero pressure: E = q'^T M q' / 2 + V over 2 s (40 steps, RK4, 4 substeps, float64) drifts
    by less than 1e-4 relative (measured 5e-6) from a swing of the double pendulum that hits no stop."""
    env = arm(friction=[0.0, 0.0])
    x = torch.stack([state(0.8, 0.5), state(-0.4, -1.0, 2.0, -3.0)])
    e0, worst, zero = env.energy(x), 0.0, torch.zeros(2, 4, dtype=F64)
    for _ in range(40):
        x = env.dynamics(x, zero)[0]
        assert bool((x[:, :2].abs() < torch.tensor(env.joint_limits, dtype=F64)).all())
        worst = max(worst, float(((env.energy(x) - e0) / e0).abs().max()))
    assert worst < 1e-4, worst


def test_pressures_follow_the_first_order_lag_exactly():
    env = arm()
    u = torch.tensor([[5.0, 1.0, 0.0, 2.0]], dtype=F64)
    after = env.dynamics(state(pressures=(1.0, 1.0, 3.0, 2.0)).unsqueeze(0), u)[0]
    decay = math.exp(-env.dt / env.tau)
    expected = u + (torch.tensor([[1.0, 1.0, 3.0, 2.0]], dtype=F64) - u) * decay
    torch.testing.assert_close(after[:, 4:8], expected, atol=1e-12, rtol=0)


def test_kinematics_round_trip_and_the_targets_lie_in_their_joint_box():
    env = make_env("muscle_arm", batch_size=2000, seed=0, dtype="float64")
    x = env.reset()["state"]
    q_star = env.inverse_kinematics(x[:, 8:10])
    assert bool((q_star >= torch.tensor(env.target_low, dtype=F64) - 1e-9).all())
    assert bool((q_star <= torch.tensor(env.target_high, dtype=F64) + 1e-9).all())
    torch.testing.assert_close(env.forward_kinematics(q_star)[1], x[:, 8:10], atol=1e-9, rtol=0)
    assert bool((x[:, :2].abs() <= env.start_spread).all()) and bool((x[:, 2:8] == 0).all())
    elbow, effector = env.forward_kinematics(torch.tensor([[math.pi / 2, 0.0], [0.0, 0.0]], dtype=F64))
    torch.testing.assert_close(
        effector, torch.tensor([[0.6, 0.0], [0.0, -0.6]], dtype=F64), atol=1e-12, rtol=0
    )


def test_the_hold_counter_success_and_the_reward():
    env = arm(pressure_cost=0.1, distance_cost=10.0)
    u = torch.full((1, 4), 2.0, dtype=F64)

    def with_target_near_the_end(held: float) -> torch.Tensor:
        """A state whose target lies 5 mm off where the links end the step (they ignore the target)."""
        start = state(0.3, 0.6, pressures=(2.0,) * 4, held=held).unsqueeze(0)
        start[0, 8:10] = env.forward_kinematics(env.dynamics(start, u)[0][0, :2])[1] + torch.tensor(
            [0.005, 0.0], dtype=F64
        )
        return start

    after, reward = env.dynamics(with_target_near_the_end(env.hold_steps - 1), u)
    distance = float(env.end_effector_distance(after))
    assert distance == pytest.approx(0.005, abs=1e-12) and float(after[0, 10]) == env.hold_steps
    assert bool(env.success(after)) and env.hold_steps == 20
    assert float(reward) == pytest.approx(-10.0 * distance - 0.1 * 8.0, abs=1e-12)
    assert (
        float(env.dynamics(with_target_near_the_end(env.hold_steps), u)[0][0, 10]) == env.hold_steps
    )  # capped
    assert not bool(env.success(env.dynamics(with_target_near_the_end(env.hold_steps - 2), u)[0]))
    far = state(target=(0.5, 0.0), held=5.0).unsqueeze(0)
    assert float(env.dynamics(far, u)[0][0, 10]) == 0.0

    rewarded = arm(pressure_cost=0.1, distance_cost=10.0, hold_reward=1.5)
    inside = with_target_near_the_end(3.0)
    assert float(rewarded.dynamics(inside, u)[1]) == pytest.approx(float(env.dynamics(inside, u)[1]) + 1.5)
    assert float(rewarded.dynamics(far, u)[1]) == float(env.dynamics(far, u)[1])  # outside the ring: no bonus


def test_joint_stops_are_inelastic():
    env = arm()
    after = env.dynamics(state(1.59, 0.0, 5.0, 0.0).unsqueeze(0), torch.zeros(1, 4, dtype=F64))[0]
    assert float(after[0, 0]) <= 1.6 and float(after[0, 2]) <= 0.0


def test_batched_steps_equal_per_copy_steps_and_the_snapshot_restores_the_draws():
    batched = make_env("muscle_arm", batch_size=5, seed=3, dtype="float64")
    start = batched.reset()
    torch.manual_seed(0)
    start["action"] = batched.full_action_spec["action"].rand()
    after = batched.step(start.clone())["next"]
    for i in range(5):
        x, r = batched.dynamics(start["state"][i], start["action"][i])
        torch.testing.assert_close(x, after["state"][i], atol=1e-12, rtol=0)
        torch.testing.assert_close(r, after["reward"][i], atol=1e-12, rtol=0)
    snapshot = batched.snapshot()
    first = batched.reset()["state"]
    batched.load_snapshot(snapshot)
    torch.testing.assert_close(batched.reset()["state"], first, atol=0, rtol=0)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"dt": 0.0}, "dt"),
        ({"substeps": 0}, "substeps"),
        ({"substeps": 1}, "substeps"),
        ({"max_pressure": float("nan")}, "max_pressure"),
        ({"pressure_time_constant": -0.1}, "pressure_time_constant"),
        ({"turns": 0}, "turns"),
        ({"moment_arms": [0.03]}, "moment_arms"),
        ({"link_masses": [1.0, -0.8]}, r"link_masses\[1\]"),
        ({"friction": [0.1, "a"]}, r"friction\[1\]"),
        ({"muscle_length": 0.31}, "muscle_length"),
        ({"joint_limits": [3.0, 2.0]}, r"joint_limits\[0\]"),
        ({"target_high": [1.0, 2.5]}, r"target_low\[1\]"),
        ({"target_low": [-1.0, -0.3]}, r"target_low\[1\]"),
        ({"tolerance": 0.0}, "tolerance"),
        ({"hold_reward": -1.0}, "hold_reward"),
        ({"render_size": 2}, "render_size"),
        ({"max_steps": 0}, "max_steps"),
    ],
)
def test_bad_parameters_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        MuscleArmEnv(**kwargs)


def test_out_of_range_and_non_finite_actions_are_one_error():
    env = make_env("muscle_arm", batch_size=2, seed=0)
    start = env.reset()
    for bad in (
        [[5.5, 0, 0, 0], [1, 1, 1, 1]],
        [[-0.1, 0, 0, 0], [1, 1, 1, 1]],
        [[float("nan"), 0, 0, 0], [1] * 4],
    ):
        start["action"] = torch.tensor(bad, dtype=torch.float32)
        with pytest.raises(ConfigError, match="action"):
            env.step(start.clone())


def test_frames_show_the_arm_and_the_target():
    env = make_env("muscle_arm", batch_size=1, seed=0, render_size=64)
    env.reset()
    frame = env.render_frames()[0]
    assert frame.shape == (64, 64, 3)
    assert tuple(frame[32, 32]) in ((150, 150, 150), (235, 235, 235))  # the shoulder at the centre
    assert (frame == (60, 200, 90)).all(-1).any()  # the target ring
    video = env.render(env.reset()["state"].repeat(3, 1), size=48)
    assert video.shape == (3, 3, 48, 48) and video.dtype.name == "uint8"


def test_the_pid_reference_reaches_and_holds_the_targets():
    """The joint-space PID (default gains, P_c = 2.5 bar) holds 32 random targets (seed 11) within 2 cm
    for 1 s within the 5 s episode, every one of them."""
    env = make_env("muscle_arm", batch_size=32, seed=11)
    controller = MuscleArmPID(env, batch_size=32)
    x, ever = env.reset()["state"], torch.zeros(32, dtype=torch.bool)
    for _ in range(env.max_steps):
        x = env.dynamics(x, controller(x))[0]
        ever |= env.success(x)
    assert bool(ever.all()), float(ever.float().mean())
    with pytest.raises(ConfigError, match="co_contraction"):
        MuscleArmPID(env, co_contraction=6.0)


@pytest.mark.slow
def test_a_short_td3_run_beats_a_random_policy(tmp_path):
    """experiment=muscle_arm_actor_critic_replay shrunk to MLP 64-64, 2,048 env steps (1,024 random, then
    one update per step), seed 0: a uniformly random pressure policy scores about -385 per 5 s episode
    (32 episodes), the greedy actor at least 150 better at the end (measured -115: about 14 s on a
    loaded core). The online CACLA preset needs far more steps to move (docs/environments.md)."""
    env = make_env("muscle_arm", batch_size=32, seed=5)
    td = env.reset()
    total = torch.zeros(32)
    for _ in range(env.max_steps):
        td["action"] = env.full_action_spec["action"].rand()
        td = env.step(td)
        total += td["next", "reward"].squeeze(-1)
        td = td["next"].clone()
    random_return = float(total.mean())
    assert -420 < random_return < -320, random_return
    cfg = compose_config(
        [
            "experiment=muscle_arm_actor_critic_replay",
            "env.kwargs.hold_reward=0",  # the random policy's reward: the env's default one
            "logger=quiet",
            "train.total_steps=2048",
            "algo.learning_starts=1024",
            "algo.batch_size=128",
            "actor.hidden=[64,64]",
            "approximator.hidden=[64,64]",
            "eval.every=2048",
            "eval.episodes=16",
            "seed=0",
        ]
    )
    summary = train(cfg, tmp_path / "run")
    final = summary["eval_history"][-1]["return_mean"]
    print(f"random {random_return:.1f}, TD3 after 2,048 steps {final:.1f}")
    assert final > random_return + 150, (final, random_return)
