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


@pytest.fixture(scope="module")
def fetch_batches():
    """HER minibatches (relabelled goals and rewards) from 400 env steps of the preset's own acting."""
    torch.manual_seed(0)
    cfg = compose_config([*PRESET, *SMALL, "algo.batch_size=64"])
    env = build_env(cfg.env, seed=3, discrete=True)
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
    stored = algorithm.replay_buffer.storage[:]
    yield info, stored, batches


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
