"""Fetch (gymnasium-robotics v4) with hindsight experience replay: the env wiring against the gym
env itself, HER's relabelling checked transition by transition against the env's own
``compute_reward`` and the episodes in storage, the input normaliser against numpy, checkpoints,
a short FetchReach run against a random policy, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector

from rltorch.algorithms import build_algorithm
from rltorch.approximators.normalizer import RunningNorm
from rltorch.envs import FETCH_TASKS, FetchEnv, goal_reward, make_env
from rltorch.envs.build import build_env, env_info
from rltorch.errors import ConfigError
from rltorch.training import compose_config, train
from rltorch.training.state import restore

pytestmark = pytest.mark.mujoco

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

REACH = ["logger=quiet", "experiment=fetch_reach"]
SMALL = ["approximator.hidden=[64,64]", "actor.hidden=[64,64]"]


@pytest.fixture(scope="module")
def reach():
    env = make_env("fetch_reach", batch_size=2, seed=0)
    yield env
    env.close()


def test_env_keys_dtypes_and_truncation(reach):
    rollout = reach.rollout(120, break_when_any_done=False)
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert rollout.get(key).dtype == torch.float32
        assert rollout.get(("next", key)).dtype == torch.float32
    assert rollout.get("observation").shape == (2, 120, 10)
    assert rollout.get("desired_goal").shape == (2, 120, 3)
    assert rollout.get(("next", "is_success")).dtype == torch.bool
    done = rollout.get(("next", "done")).squeeze(-1)
    assert torch.equal(rollout.get(("next", "truncated")).squeeze(-1), done)
    assert not rollout.get(("next", "terminated")).any()  # never a termination: learners bootstrap
    assert done[0].nonzero().squeeze(-1).tolist() == [49, 99]
    # ("next", ...) holds the true last state of an episode, the next step starts a new one
    jump = (rollout.get(("next", "achieved_goal"))[:, :-1] - rollout.get("achieved_goal")[:, 1:]).norm(dim=-1)
    assert (jump > 1e-7).nonzero()[:, 1].unique().tolist() == [49, 99]
    goal_change = (rollout.get("desired_goal")[:, 1:] - rollout.get("desired_goal")[:, :-1]).norm(dim=-1)
    assert (goal_change > 0).nonzero()[:, 1].unique().tolist() == [49, 99]


def test_reward_and_success_are_the_envs_own(reach):
    rollout = reach.rollout(50, break_when_any_done=False)
    achieved = rollout.get(("next", "achieved_goal")).reshape(-1, 3)
    desired = rollout.get(("next", "desired_goal")).reshape(-1, 3)
    env_reward = reach.compute_reward(achieved.double().numpy(), desired.double().numpy())
    assert np.allclose(rollout.get(("next", "reward")).reshape(-1).numpy(), env_reward)
    assert torch.equal(goal_reward(achieved, desired), rollout.get(("next", "reward")).reshape(-1, 1))
    success = rollout.get(("next", "is_success")).reshape(-1)
    assert torch.equal(success, goal_reward(achieved, desired).reshape(-1) == 0)


def test_goal_reward_matches_compute_reward_sparse_and_dense():
    generator = torch.Generator().manual_seed(1)
    achieved = torch.rand(4000, 3, generator=generator, dtype=torch.float64) * 0.2
    desired = achieved + torch.randn(4000, 3, generator=generator, dtype=torch.float64) * 0.04
    for reward_type in ("sparse", "dense"):
        env = FetchEnv("fetch_push", batch_size=1, reward_type=reward_type)
        expected = env.compute_reward(achieved.numpy(), desired.numpy())
        ours = goal_reward(achieved, desired, reward_type).reshape(-1).numpy()
        assert np.allclose(ours, expected, atol=1e-12), reward_type
        if reward_type == "sparse":
            assert 0.2 < (expected == 0).mean() < 0.8  # both sides of the 5 cm threshold are exercised
        env.close()


def test_seeding_draws_the_same_goals():
    env = make_env("fetch_reach", batch_size=3)
    env.set_seed(7)
    first = env.reset().get("desired_goal")
    env.set_seed(7)
    again = env.reset().get("desired_goal")
    env.set_seed(8)
    other = env.reset().get("desired_goal")
    env.close()
    assert torch.equal(first, again) and not torch.equal(first, other)
    assert not torch.equal(first[0], first[1])  # copies draw different goals


def her_algorithm(overrides=()):
    cfg = compose_config([*REACH, *SMALL, "env.num_envs=2", "algo.frames_per_batch=200", *overrides])
    env = build_env(cfg.env, seed=3, discrete=False)
    return cfg, env, build_algorithm(cfg, env_info(cfg.env, env))


def fill(env, algorithm, frames: int = 400):
    """Random-policy episodes from 2 copies written as the training loop writes them."""
    collector = Collector(
        env, algorithm.acting_policy, frames_per_batch=algorithm.frames_per_batch, total_frames=frames
    )
    for batch in collector:
        algorithm.replay_buffer.extend(algorithm.transitions(batch))
    collector.shutdown()


@pytest.fixture(scope="module")
def filled():
    torch.manual_seed(0)
    cfg, env, algorithm = her_algorithm()
    fill(env, algorithm)
    yield cfg, env, algorithm
    env.close()


def test_her_relabelled_rewards_equal_compute_reward(filled):
    _, env, algorithm = filled
    batch = algorithm.replay_buffer.sample(4096)
    achieved = batch.get(("next", "achieved_goal")).double().numpy()
    desired = batch.get("desired_goal").double().numpy()
    expected = env.base_env.compute_reward(achieved, desired)
    assert np.array_equal(batch.get(("next", "reward")).reshape(-1).numpy(), expected.astype(np.float32))
    assert torch.equal(batch.get("desired_goal"), batch.get(("next", "desired_goal")))
    assert (expected == 0).mean() > 0.1  # relabelling makes successes common (random acting: rare)


def test_her_goals_come_from_later_steps_of_the_same_episode(filled):
    _, _, algorithm = filled
    buffer = algorithm.replay_buffer
    storage = buffer.storage[:]
    stored_goal = storage.get("desired_goal")
    next_achieved = storage.get(("next", "achieved_goal"))
    # the storage holds whole 50-step episodes of one copy each: achieved goals run on within a block
    jump = (next_achieved[:-1] - storage.get("achieved_goal")[1:]).norm(dim=-1)
    assert set((jump > 1e-7).nonzero().squeeze(-1).add(1).tolist()) == set(range(50, len(storage), 50))
    relabelled_total = sampled_total = 0
    for _ in range(4):
        batch = buffer.sample(2048)
        index = batch.get("index")
        relabelled = (batch.get("desired_goal") != stored_goal[index]).any(-1)
        relabelled_total += int(relabelled.sum())
        sampled_total += index.numel()
        goals = batch.get("desired_goal")[relabelled]
        rows = index[relabelled]
        # where does each new goal come from? (continuous values: an exact match is the source)
        match = (goals[:, None, :] == next_achieved[None, :, :]).all(-1)
        assert match.any(1).all()
        source_first = match.float().argmax(1)
        source_last = match.shape[1] - 1 - match.flip(1).float().argmax(1)
        assert torch.equal(source_first // 50, rows // 50) and torch.equal(source_last // 50, rows // 50)
        assert (source_first >= rows).all()  # a future goal, never one of an earlier step
    share = relabelled_total / sampled_total
    assert abs(share - 0.8) < 3 * (0.8 * 0.2 / sampled_total) ** 0.5 + 1e-3


def test_her_samples_from_the_newest_episodes_after_the_buffer_wraps():
    """Past capacity (a 1M-transition FetchPush run past 1M env steps) the episode cache is rebuilt
    on every write: TorchRL 0.14's cache key compared index tensors with ``!=`` and raised."""
    torch.manual_seed(0)
    _, env, algorithm = her_algorithm(["algo.buffer_size=300", "algo.batch_size=64"])
    buffer = algorithm.replay_buffer
    collector = Collector(env, algorithm.acting_policy, frames_per_batch=200, total_frames=1000)
    for written, batch in enumerate(collector, start=1):
        buffer.extend(algorithm.transitions(batch))
        assert len(buffer) == min(200 * written, 300)
        stored = buffer.storage[:]
        next_achieved = stored.get(("next", "achieved_goal"))
        sample = buffer.sample(512)
        index = sample.get("index")
        relabelled = (sample.get("desired_goal") != stored.get("desired_goal")[index]).any(-1)
        goals, rows = sample.get("desired_goal")[relabelled], index[relabelled]
        match = (goals[:, None, :] == next_achieved[None, :, :]).all(-1)
        assert relabelled.any() and match.any(1).all()
        assert torch.equal(match.float().argmax(1) // 50, rows // 50)  # the same (newest) episode
    collector.shutdown()
    env.close()


def test_her_relabelling_reads_only_the_achieved_goals_and_samples_what_torchrl_samples(filled):
    """The buffer's ``_sample`` gathers one key of the goal rows (TorchRL's gathers them whole) and
    otherwise is TorchRL's: from the same generator state both give the same minibatch."""
    from torchrl.data import HERReplayBuffer

    _, _, algorithm = filled
    buffer = algorithm.replay_buffer
    for strategy in ("future", "final", "episode", "random"):
        buffer.strategy = type(buffer.strategy)(strategy)
        torch.manual_seed(11)
        ours, _ = buffer._sample(512)
        torch.manual_seed(11)
        theirs, _ = HERReplayBuffer._sample(buffer, 512)
        assert (ours == theirs).all(), strategy
    buffer.strategy = type(buffer.strategy)("future")
    gathered = []
    storage = buffer.storage
    original_get = storage.get
    storage.get = lambda index, *a, **k: gathered.append(len(index)) or original_get(index, *a, **k)
    try:
        buffer._sample(512)
    finally:
        del storage.get
    assert gathered == [512]  # the minibatch itself; the 409 goal rows read one key


def test_her_ratio_is_configurable():
    torch.manual_seed(0)
    _, env, algorithm = her_algorithm(["algo.her.ratio=0.25"])
    fill(env, algorithm, frames=200)
    storage = algorithm.replay_buffer.storage[:]
    batch = algorithm.replay_buffer.sample(4000)
    relabelled = (batch.get("desired_goal") != storage.get("desired_goal")[batch.get("index")]).any(-1)
    assert abs(float(relabelled.float().mean()) - 0.25) < 0.03
    env.close()


def test_network_input_joins_the_goal_after_relabelling(filled):
    _, _, algorithm = filled
    batch = algorithm.prepare(algorithm.replay_buffer.sample(512))
    norm = algorithm.network_input.norm
    joined = torch.cat([batch.get("observation"), batch.get("desired_goal")], -1)
    assert torch.allclose(batch.get("network_input"), norm(joined))
    joined_next = torch.cat([batch.get(("next", "observation")), batch.get(("next", "desired_goal"))], -1)
    assert torch.allclose(batch.get(("next", "network_input")), norm(joined_next))


def test_running_norm_matches_numpy_and_clips():
    generator = torch.Generator().manual_seed(2)
    norm = RunningNorm(3, clip=5.0)
    chunks = [
        torch.randn(100, 3, generator=generator) * torch.tensor([1.0, 10.0, 0.001]) + 4 for _ in range(5)
    ]
    for chunk in chunks:
        norm.update(chunk)
    data = torch.cat(chunks).double().numpy()
    assert np.allclose(norm.mean.numpy(), data.mean(0), atol=1e-5)
    expected_std = np.maximum(data.std(0), 0.01)  # eps floor of the HER baselines
    assert np.allclose(norm.std.numpy(), expected_std, rtol=1e-4)
    far = norm(torch.tensor([[1e6, -1e6, 4.0]]))
    assert far[0, 0] == 5.0 and far[0, 1] == -5.0
    restored = RunningNorm(3)
    restored.load_state_dict(norm.state_dict())
    assert torch.equal(restored(torch.cat(chunks)), norm(torch.cat(chunks)))


@pytest.mark.slow
def test_checkpoint_restores_normaliser_and_her_buffer(tmp_path):
    cfg = compose_config(
        [*REACH, *SMALL, "train.total_steps=300", "eval.every=0", "eval.episodes=2", "checkpoint.every=100"]
    )
    summary = train(cfg, tmp_path / "run")
    assert summary["env_steps"] == 300
    from rltorch.training import checkpoint as ckpt
    from rltorch.training.parts import build_parts

    path = ckpt.latest_checkpoint(tmp_path / "run" / "checkpoints")
    state = ckpt.load_checkpoint(path)
    parts = build_parts(cfg, env_seed=0)
    restore(parts, state, path, cfg)
    algorithm = parts.algorithm
    assert len(algorithm.replay_buffer) == 300
    assert (
        float(algorithm.network_input.norm.count) == 2 * 300
    )  # observations with desired and achieved goals
    torch.manual_seed(5)
    first = algorithm.replay_buffer.sample(64)
    again = build_parts(cfg, env_seed=0)
    restore(again, ckpt.load_checkpoint(path), path, cfg)
    torch.manual_seed(5)
    second = again.algorithm.replay_buffer.sample(64)
    assert torch.equal(first.get("desired_goal"), second.get("desired_goal"))
    assert torch.equal(first.get(("next", "reward")), second.get(("next", "reward")))
    parts.env.close()
    again.env.close()


@pytest.mark.slow
def test_killed_fetch_run_resumes(tmp_path):
    overrides = [
        *REACH,
        *SMALL,
        "train.total_steps=400",
        "eval.every=0",
        "eval.episodes=2",
        "checkpoint.every=200",
    ]
    run = tmp_path / "run"
    first = train(compose_config(overrides), run)
    final = torch.load(first["final_checkpoint"], weights_only=True)["algorithm"]["modules"]
    # as if killed after the 200-step checkpoint: the newer checkpoint and the summary are gone
    (run / "summary.json").unlink()
    for path in sorted((run / "checkpoints").glob("step_*.pt"))[1:]:
        path.unlink()
    summary = train(compose_config(overrides), run, resume=True)
    assert summary["env_steps"] == 400 and summary["segments"] == 2
    # every copy's MuJoCo state, goal and generator came back: the same run as the uninterrupted one
    assert summary["eval"] == first["eval"] and summary["updates"] == first["updates"]
    resumed = torch.load(summary["final_checkpoint"], weights_only=True)["algorithm"]["modules"]
    assert all(torch.equal(final[key], resumed[key]) for key in final)


def test_a_fetch_snapshot_continues_every_copy_exactly():
    """Two envs, one restored from the other's snapshot mid-episode, step on bit for bit, across resets."""
    actions = torch.rand(120, 3, 4, generator=torch.Generator().manual_seed(0)) * 2 - 1
    source = make_env("fetch_push", batch_size=3, seed=1)
    carrier = source.reset()
    for t in range(30):
        _, carrier = source.step_and_maybe_reset(carrier.set("action", actions[t]))
    copy = make_env("fetch_push", batch_size=3, seed=2)
    copy.reset()
    copy.load_snapshot(source.snapshot())
    twin = carrier.clone()
    for t in range(30, 120):  # through the end of the first episode and the partial resets after it
        out, carrier = source.step_and_maybe_reset(carrier.set("action", actions[t]))
        out_copy, twin = copy.step_and_maybe_reset(twin.set("action", actions[t]))
        for key in ("observation", "achieved_goal", "desired_goal", "reward", "is_success"):
            assert torch.equal(out["next", key], out_copy["next", key]), (t, key)
    source.close()
    copy.close()


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_short_fetch_reach_run_beats_random(tmp_path):
    """DDPG + HER on FetchReach-v4 for 2,000 steps, judged on 20 goals of a seed neither training
    nor evaluation during training used. Measured (seed 0): 0.1 of these goals after 1,200 and
    after 1,500 steps, so the run stays at 2,000; a random policy reaches the goal in about 10% of
    episodes."""
    cfg = compose_config([*REACH, *SMALL, "train.total_steps=2000", "eval.every=0", "checkpoint.every=0"])
    train(cfg, tmp_path / "run")
    from rltorch.training.evaluation import evaluate
    from rltorch.training.state import load_run

    cfg, parts = load_run(tmp_path / "run")
    judge = build_env(cfg.env, num_envs=20, seed=0, discrete=False)
    learned = evaluate(judge, parts.algorithm.eval_policy, max_steps=50, seed=424242)
    random = evaluate(
        judge, lambda td: td.set("action", torch.rand(20, 4) * 2 - 1), max_steps=50, seed=424242
    )
    judge.close()
    assert learned.success_rate >= 0.8
    assert random.success_rate <= 0.3


@pytest.mark.slow
def test_tensorboard_has_success_rate_and_a_video(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = compose_config(
        ["experiment=fetch_reach", *SMALL, "train.total_steps=200", "eval.every=100", "eval.episodes=2"]
        + ["logger.progress=false", "checkpoint.every=0"]
    )
    summary = train(cfg, tmp_path / "run")
    assert 0.0 <= summary["eval"]["success_rate"] <= 1.0
    assert all("success_rate" in entry for entry in summary["eval_history"])
    events = EventAccumulator(str(tmp_path / "run" / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    tags = events.Tags()
    assert {"eval/success_rate", "train/success_rate", "eval/return_mean"} <= set(tags["scalars"])
    if "eval/video" in tags["images"]:  # MuJoCo renders offscreen (EGL) on this machine
        video = events.Images("eval/video")[-1]
        assert video.width >= 240 and video.height >= 240


@pytest.mark.slow
def test_bad_inputs_name_the_key():
    with pytest.raises(ConfigError, match="fetch_reachh.*available.*fetch_reach"):
        build_env(compose_config([*REACH, "env.name=fetch_reachh"]).env, discrete=False)
    with pytest.raises(ConfigError, match="reward_type"):
        FetchEnv("fetch_reach", reward_type="shaped")
    cases = {
        "algo.her.enabled=true needs a goal-conditioned env": [
            "experiment=pendulum_actor_critic_replay",
            "algo.her.enabled=true",
        ],
        "frames_per_batch / env.num_envs = 60": [*REACH, "algo.frames_per_batch=120"],
        "buffer_size .* multiple of the episode length": [*REACH, "algo.buffer_size=1010"],
        "algo.her.strategy": [*REACH, "algo.her.strategy=later"],
        "approximator='fuzzy' reads the physical state": [
            "algo=actor_critic_replay",
            "env=fetch_reach",
            "approximator=fuzzy",
        ],
        "algo.her.ratio must be in": [*REACH, "algo.her.ratio=1.5"],
    }
    for message, overrides in cases.items():
        cfg = compose_config(["logger=quiet", *overrides])
        with pytest.raises(ConfigError, match=message):
            from rltorch.training.app import check_config
            from rltorch.training.parts import build_parts

            check_config(cfg)
            build_parts(cfg, env_seed=0)
    assert sorted(FETCH_TASKS) == ["fetch_pick_and_place", "fetch_push", "fetch_reach", "fetch_slide"]


@pytest.mark.parametrize("task", ["fetch_push", "fetch_pick_and_place", "fetch_slide"])
def test_every_task_builds_with_goals(task):
    env = make_env(task, batch_size=1, seed=0)
    data = env.rollout(3)
    assert data.get("observation").shape[-1] == 25 and data.get("desired_goal").shape[-1] == 3
    env.close()
