"""Averaging RL on Fetch (``experiment=fetch_reach_averaging``, issue 23 §3): the averaging network
as the critic of approximate Q-learning + HER on FetchReach-v4 keeps deck 001's bound on Fetch's own
inputs, max|theta_k| <= max(max|theta_0|, r_max / (1 - gamma)) at every update, r_max = 1 for the
sparse {-1, 0} rewards hindsight relabelling writes."""

from __future__ import annotations

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torchrl.collectors import Collector

from rltorch.algorithms import build_algorithm
from rltorch.envs.build import build_env, env_info
from rltorch.training import compose_config, train

pytestmark = [
    pytest.mark.mujoco,
    pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning"),
]

PRESET = ["logger=quiet", "experiment=fetch_reach_averaging"]
SMALL = ["approximator.hidden=[32]", "approximator.num_prototypes=32", "approximator.top_k=8"]
FETCH_R_MAX = 1.0


def head_parameters(algorithm) -> list[torch.Tensor]:
    return [p for name, p in algorithm.loss.named_parameters() if name.endswith("theta")]


def head_max(algorithm) -> float:
    return max(float(p.detach().abs().max()) for p in head_parameters(algorithm))


def her_minibatches(preset: list[str], *, env_seed: int, discrete: bool):
    """(info, storage, 40 HER minibatches of 64) from 400 env steps of ``preset``'s own acting:
    relabelled goals and rewards as training samples them."""
    torch.manual_seed(0)
    cfg = compose_config([*preset, *SMALL, "algo.batch_size=64"])
    env = build_env(cfg.env, seed=env_seed, discrete=discrete)
    info = env_info(cfg.env, env)
    algorithm = build_algorithm(cfg, info)
    collector = Collector(
        env, algorithm.acting_policy, frames_per_batch=algorithm.frames_per_batch, total_frames=400
    )
    for batch in collector:
        algorithm.replay_buffer.extend(algorithm.transitions(batch))
    collector.shutdown()
    env.close()
    batches = [algorithm.replay_buffer.sample() for _ in range(40)]
    return info, algorithm.replay_buffer.storage[:], batches


@pytest.fixture(scope="module")
def fetch_batches():
    """The Q-learner preset's HER minibatches (81-action grid)."""
    return her_minibatches(PRESET, env_seed=3, discrete=True)


def test_relabelled_fetch_rewards_are_the_bound_s_r_max(fetch_batches):
    _, _, batches = fetch_batches
    rewards = torch.cat([batch.get(("next", "reward")).reshape(-1) for batch in batches])
    assert set(rewards.unique().tolist()) == {-1.0, 0.0}


@pytest.mark.slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    scale=st.floats(0.0, 200.0),
    gamma=st.floats(0.0, 0.99),
    head_lr=st.floats(0.01, 1.0),
    trunk=st.sampled_from(["frozen", "averaging", "standard"]),
    target_update=st.sampled_from(["none", "hard", "soft"]),
    reduction=st.sampled_from(["mean", "per_parameter"]),
    seed=st.integers(0, 10_000),
)
def test_averaging_head_stays_within_its_bound_on_fetch_inputs(
    fetch_batches, scale, gamma, head_lr, trunk, target_update, reduction, seed
):
    info, stored, batches = fetch_batches
    torch.manual_seed(seed)
    cfg = compose_config(
        [
            *PRESET,
            *SMALL,
            f"algo.gamma={gamma}",
            f"algo.head_lr={head_lr}",
            f"algo.trunk={trunk}",
            f"algo.target_update={target_update}",
            "algo.target_period=5",
            f"algo.double_q={target_update != 'none'}",
            f"algo.reduction={reduction}",
            "approximator.init=uniform",
            f"approximator.init_low={-scale}",
            f"approximator.init_high={scale}",
        ]
    )
    algorithm = build_algorithm(cfg, info)
    algorithm.network_input.update_stats(stored)
    bound = max(head_max(algorithm), FETCH_R_MAX / (1 - gamma)) + 1e-4
    for batch in batches:
        algorithm.update(algorithm.prepare(batch.clone()))
        assert head_max(algorithm) <= bound


@pytest.mark.slow
def test_preset_trains_on_fetch_reach_within_the_bound(tmp_path):
    """A short seeded run of the preset end to end (collector, HER buffer, Adam trunk, SGD averaging
    head; one update per env step once two whole episodes per copy are stored): its head leaves 0
    and stays inside r_max / (1 - gamma) = 50."""
    cfg = compose_config(
        [*PRESET, *SMALL, "train.total_steps=600", "eval.every=0", "eval.episodes=2", "checkpoint.every=0"]
    )
    summary = train(cfg, tmp_path / "run")
    assert summary["env_steps"] == 600 and summary["updates"] == 400 and not summary["diverged"]
    from rltorch.training.state import load_run

    _, parts = load_run(tmp_path / "run")
    assert 0.1 < head_max(parts.algorithm) <= FETCH_R_MAX / (1 - float(cfg.algo.gamma))
    parts.env.close()


AC_PRESET = ["logger=quiet", "experiment=fetch_reach_ddpg_averaging"]


@pytest.fixture(scope="module")
def fetch_ac_batches():
    """The replay actor-critic preset's HER minibatches (its own Gaussian acting)."""
    return her_minibatches(AC_PRESET, env_seed=4, discrete=False)


def critic_heads(algorithm) -> list[torch.Tensor]:
    return [critic.head.theta for critic in algorithm.loss.critics]


@pytest.mark.slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    scale=st.floats(0.0, 200.0),
    gamma=st.floats(0.0, 0.99),
    head_lr=st.floats(0.01, 1.0),
    trunk=st.sampled_from(["frozen", "averaging", "standard"]),
    loss=st.sampled_from(["ddpg", "td3"]),
    reduction=st.sampled_from(["mean", "sum", "per_parameter"]),
    tau=st.floats(0.001, 1.0),
    seed=st.integers(0, 10_000),
)
def test_the_actor_critic_s_averaging_critics_stay_within_their_bound_on_fetch_inputs(
    fetch_ac_batches, scale, gamma, head_lr, trunk, loss, reduction, tau, seed
):
    """Every critic and actor step of DDPG / TD3 keeps max|theta_k| of each critic head within
    max(max|theta_0|, r_max / (1 - gamma)): y is a convex combination of target heads plus r, and each
    SGD step (``sum`` only when the batch mass of every entry is <= 1 / head_lr) a convex combination."""
    info, stored, batches = fetch_ac_batches
    torch.manual_seed(seed)
    if reduction == "sum":
        head_lr = head_lr / len(batches[0])
    cfg = compose_config(
        [
            *AC_PRESET,
            *SMALL,
            f"algo.loss={loss}",
            f"algo.gamma={gamma}",
            f"algo.head_lr={head_lr}",
            f"algo.trunk={trunk}",
            f"algo.reduction={reduction}",
            f"algo.tau={tau}",
            "algo.policy_delay=1",
            "approximator.init=uniform",
            f"approximator.init_low={-scale}",
            f"approximator.init_high={scale}",
        ]
    )
    algorithm = build_algorithm(cfg, info)
    algorithm.network_input.update_stats(stored)
    start = [head.detach().clone() for head in critic_heads(algorithm)]
    bound = max(max(float(h.abs().max()) for h in start), FETCH_R_MAX / (1 - gamma)) + 1e-4
    for batch in batches:
        algorithm.update(algorithm.prepare(batch.clone()))
        assert max(float(h.detach().abs().max()) for h in critic_heads(algorithm)) <= bound
    assert any(not torch.equal(h.detach(), h0) for h, h0 in zip(critic_heads(algorithm), start, strict=True))


def test_adam_on_the_averaging_heads_leaves_the_bound():
    """The bound is the optimizer's as much as the rule's: the same averaging loss stepped by Adam at
    a large rate leaves max(max|theta_0|, r_max / (1 - gamma)) on a one-entry toy, plain SGD does not."""
    from rltorch.algorithms.optim import make_optimizer
    from rltorch.objectives.functional import averaging_loss

    weights = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    targets = torch.tensor([-1.0, 0.0])
    for name, inside in (("sgd", True), ("adam", False)):
        theta = torch.nn.Parameter(torch.tensor([-0.9, -0.05]))
        optimizer = make_optimizer(name, [theta], 1.0)
        largest = 0.0
        for _ in range(5):
            optimizer.zero_grad()
            averaging_loss(weights, theta.expand(2, 2), targets).mean().backward()
            optimizer.step()
            largest = max(largest, float(theta.detach().abs().max()))
        assert (largest <= 1.0) is inside, (name, largest)


def test_reduction_other_than_mean_needs_the_averaging_update():
    from rltorch.errors import ConfigError

    cfg = compose_config(["logger=quiet", "experiment=fetch_reach", "algo.reduction=per_parameter"])
    env = build_env(cfg.env, seed=0, discrete=False)
    try:
        with pytest.raises(
            ConfigError, match="algo.reduction=per_parameter applies to algo.update=averaging"
        ):
            build_algorithm(cfg, env_info(cfg.env, env))
    finally:
        env.close()
