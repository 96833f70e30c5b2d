"""The cascade cart-pole (outer PID position loop in the env, the agent as the inner angle loop)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from rltorch.envs import CascadeCartPoleEnv, make_env
from rltorch.envs.build import build_env, env_info
from rltorch.errors import ConfigError
from rltorch.training import compose_config, train
from rltorch.training.evaluation import evaluate


def test_registered_with_a_state_space():
    env = make_env("cartpole_cascade", batch_size=3, seed=0)
    assert isinstance(env, CascadeCartPoleEnv)
    cfg = compose_config(["experiment=cartpole_cascade"])
    built = build_env(cfg.env, num_envs=2, seed=0, discrete=False, algorithm="actor_critic")
    info = env_info(cfg.env, built)
    assert info.state.names == ("angle error", "angular velocity")
    assert info.state.periodic == ()
    x = torch.tensor([[0.1, -0.5]])
    assert torch.equal(info.state.from_observation(x), x) and torch.equal(info.state.to_observation(x), x)
    assert info.max_steps == 1000 and info.action_high.item() == 10.0


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_specs(batch_size):
    env = CascadeCartPoleEnv(batch_size, seed=0, reference_period=0.1)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td["observation"].shape == (*batch_size, 2)
    assert td["state"].shape == (*batch_size, 4) and td["x_ref"].shape == (*batch_size, 1)


def test_outer_loop_sign_moves_the_cart_toward_the_reference():
    """The PID's theta_ref leans the pole toward x_ref; with an ideal inner loop (theta = theta_ref,
    the cart accelerating at g tan theta) the cart reaches the reference."""
    env = CascadeCartPoleEnv(2, seed=0)
    env.pid.reset()
    x_ref = torch.tensor([[0.5], [-0.5]])
    x = torch.zeros(2, 1)
    theta_ref = env.outer_loop(x_ref, x)
    assert theta_ref[0, 0] > 0 > theta_ref[1, 0]  # lean right to go right
    assert torch.allclose(theta_ref.abs(), torch.tensor(0.07 * 0.5))  # Kp (x_ref - x), no D kick
    x_dot = torch.zeros(2, 1)
    env.pid.reset()
    for _ in range(int(15 / env.tau)):
        theta_ref = env.outer_loop(x_ref, x)
        assert theta_ref.abs().max() <= env.theta_ref_max + 1e-7
        x_dot = x_dot + env.tau * 9.8 * theta_ref.tan()
        x = x + env.tau * x_dot
    assert (x - x_ref).abs().max() < 0.02 and x_dot.abs().max() < 0.02


def test_cascade_with_a_classical_inner_loop_tracks_the_reference():
    env = CascadeCartPoleEnv(8, seed=1, reference_period=None)
    td = env.reset()
    for _ in range(750):  # 15 s with F = 50 e + 8 theta_dot
        obs = td["observation"]
        td["action"] = (50 * obs[..., :1] + 8 * obs[..., 1:]).clamp(-10, 10)
        td = env.step(td)
        assert not td["next", "terminated"].any()
        td = step_mdp(td)
    assert (td["state"][:, 0] - td["x_ref"][:, 0]).abs().max() < 0.05


def test_partial_reset_restarts_only_those_pid_copies():
    env = CascadeCartPoleEnv(3, ki=0.5, seed=0)
    td = env.reset()
    for _ in range(20):
        td["action"] = torch.full((3, 1), 2.0)
        td = step_mdp(env.step(td))
    integral = env.pid.integral.clone()
    assert (integral != 0).all()
    td["_reset"] = torch.tensor([[True], [False], [False]])
    out = env.reset(td, set_state=False)
    state = out["state"]
    # copy 0 restarted: a new start, one PID step from a zero integral (I = e dt)
    e0 = out["x_ref"][0, 0] - state[0, 0]
    assert torch.allclose(env.pid.integral[0], (e0 * env.tau).reshape(1))
    assert torch.equal(env.pid.prev_measurement[0], state[0, :1])
    assert out["step_count"][0, 0] == 0 and state[0].abs().max() <= 0.05
    # the others keep their PID state, state, reference, theta_ref and step count
    assert torch.equal(env.pid.integral[1:], integral[1:])
    for key in ("state", "x_ref", "theta_ref", "step_count"):
        assert torch.equal(out[key][1:], td[key][1:]), key
    assert (out["step_count"][1:] == 20).all()


def test_reference_steps_every_reference_period():
    env = CascadeCartPoleEnv(64, seed=3, reference_period=0.1, reference_range=(-0.8, 0.6))  # 5 steps
    td = env.reset()
    refs = [td["x_ref"].clone()]
    for _ in range(20):
        td["action"] = torch.zeros(64, 1)
        td = step_mdp(env.step(td))
        refs.append(td["x_ref"].clone())
    refs = torch.stack(refs)  # [21, 64, 1]
    changed = (refs[1:] != refs[:-1]).any(-1).any(-1)
    assert changed.tolist() == [(k + 1) % 5 == 0 for k in range(20)]
    assert refs.min() >= -0.8 and refs.max() <= 0.6 and refs[0].std() > 0.2
    constant = CascadeCartPoleEnv(4, seed=3, reference_period=None)
    td = constant.reset()
    first = td["x_ref"].clone()
    for _ in range(300):  # no reset: the copies keep stepping (and falling), the reference stays
        td["action"] = torch.zeros(4, 1)
        td = step_mdp(constant.step(td))
        assert torch.equal(td["x_ref"], first)


def test_set_state_reset_and_reward():
    env = CascadeCartPoleEnv(1, reference_period=None, seed=0)
    start = TensorDict({"state": torch.zeros(1, 4), "x_ref": torch.full((1, 1), 0.5)}, [1])
    td = env.reset(start, set_state=True)
    assert torch.equal(td["state"], torch.zeros(1, 4)) and td["x_ref"].item() == 0.5
    assert td["theta_ref"].item() == pytest.approx(0.035)
    assert td["observation"][0, 0].item() == pytest.approx(-0.035)
    td["action"] = torch.full((1, 1), 5.0)
    nxt = env.step(td)["next"]
    e, w = nxt["observation"][0].tolist()
    assert nxt["reward"].item() == pytest.approx(-(10 * e**2 + 0.5 * w**2 + 0.1 * 0.25), rel=1e-5)
    # past the angle limit: terminated, with the penalty
    td = env.reset(TensorDict({"state": torch.tensor([[0.0, 0.0, 0.39, 2.0]])}, [1]), set_state=True)
    td["action"] = torch.zeros(1, 1)
    nxt = env.step(td)["next"]
    assert nxt["terminated"].item() and nxt["reward"].item() < -100


@pytest.mark.slow
def test_short_actor_critic_run_beats_a_random_policy(tmp_path):
    cfg = compose_config(
        [
            "experiment=cartpole_cascade",
            "logger=quiet",
            "train.total_steps=262144",
            "eval.every=0",
            "checkpoint.every=10000000",
        ]
    )
    summary = train(cfg, tmp_path / "run")
    learned = summary["eval"]["return_mean"]
    env = build_env(
        cfg.env, num_envs=cfg.eval.episodes, seed=cfg.eval.seed, discrete=False, algorithm="cacla"
    )
    torch.manual_seed(0)

    def random_policy(td):
        td["action"] = torch.empty(*td.batch_size, 1).uniform_(-10.0, 10.0)
        return td

    random_return = evaluate(env, random_policy, max_steps=1000, seed=cfg.eval.seed).return_mean
    assert random_return < -90
    assert learned > -15, summary["eval_history"]
    assert summary["train_wall_time_s"] < 30


@pytest.mark.slow
def test_compose_config_trains_checkpoints_and_resumes(tmp_path):
    small = [
        "experiment=cartpole_cascade",
        "logger=quiet",
        "env.num_envs=16",
        "env.max_steps=100",
        "algo.frames_per_batch=128",
        "eval.every=512",
        "eval.episodes=2",
        "checkpoint.every=512",
    ]
    run_dir = tmp_path / "run"
    first = train(compose_config([*small, "train.total_steps=1024"]), run_dir)
    assert first["env_steps"] == 1024 and first["updates"] == 8 and not first["diverged"]
    assert (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").iterdir())
    (run_dir / "summary.json").unlink()
    resumed = train(compose_config([*small, "train.total_steps=2048"]), run_dir, resume=True)
    assert resumed["env_steps"] == 2048 and resumed["updates"] == 16
    assert [h["env_steps"] for h in resumed["eval_history"]] == [512, 1024, 1536, 2048]
    assert math.isfinite(resumed["eval"]["return_mean"])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kp": -0.1}, "kp"),
        ({"ki": -1.0}, "ki"),
        ({"kd": float("nan")}, "kd"),
        ({"reference_range": (-3.0, 1.0)}, "reference_range"),
        ({"reference_range": (0.5, -0.5)}, "reference_range"),
        ({"reference_range": 1.0}, "reference_range"),
        ({"reference_period": 0.0}, "reference_period"),
        ({"reference_period": -5.0}, "reference_period"),
        ({"reference_period": 0.03}, "reference_period"),
        ({"reference_period": float("inf")}, "reference_period"),
        ({"theta_ref_max": 0.5}, "theta_ref_max"),
        ({"theta_ref_max": 0.0}, "theta_ref_max"),
        ({"reward_weights": (1.0, 2.0)}, "reward_weights"),
        ({"termination_penalty": -1.0}, "termination_penalty"),
        ({"max_steps": 0}, "max_steps"),
        ({"force_max": 0.0}, "force_max"),
    ],
)
def test_bad_inputs(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        CascadeCartPoleEnv(2, **kwargs)
