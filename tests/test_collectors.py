"""Collector backends: the async worker process acts with the learner's newest weights (and
normaliser statistics), and a run with it trains, checkpoints and resumes like a local one."""

from __future__ import annotations

import pytest
import torch

from rltorch.training import compose_config, train
from rltorch.training.collectors import build_collector
from rltorch.training.parts import build_parts

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")

DETERMINISTIC = [
    "logger=quiet",
    "algo=actor_critic_replay",
    "algo.exploration.start=0",
    "algo.input_norm=true",
    "env.num_envs=4",
    "algo.frames_per_batch=32",
    "algo.learning_starts=0",
]


@pytest.mark.slow
@pytest.mark.subprocess
def test_async_worker_acts_with_the_learners_latest_weights_and_statistics():
    cfg = compose_config([*DETERMINISTIC, "collector.backend=async"])
    parts = build_parts(cfg, env_seed=0)
    algorithm = parts.algorithm
    collector = build_collector(cfg, parts, random_frames=0)
    try:
        batches = iter(collector)
        first = next(batches)
        with torch.no_grad():  # change the actor and the normaliser in the learner only
            for parameter in algorithm.actor.parameters():
                parameter.add_(0.3 * torch.randn_like(parameter))
            algorithm.network_input.update_stats(first.reshape(-1))
        next(batches)  # requested before the change: old weights
        third = next(batches).reshape(-1)
        with torch.no_grad():
            expected = algorithm.eval_policy(third.select("observation").clone()).get("action")
        assert torch.allclose(third.get("action"), expected, atol=1e-5)
        with torch.no_grad():
            old = first.reshape(-1)
            assert not torch.allclose(
                old.get("action"), algorithm.eval_policy(old.select("observation").clone()).get("action")
            )
    finally:
        collector.shutdown()
        parts.env.close()


@pytest.mark.slow
@pytest.mark.subprocess
def test_async_run_trains_and_resumes(tmp_path):
    overrides = ["logger=quiet", "experiment=smoke", "algo=actor_critic_replay", "collector.backend=async"]
    overrides += ["train.total_steps=512", "eval.every=256", "checkpoint.every=256"]
    summary = train(compose_config(overrides), tmp_path / "run")
    assert summary["env_steps"] == 512 and summary["updates"] > 0 and not summary["diverged"]
    assert torch.get_num_threads() == 1  # train.num_threads, whatever the collector's shutdown set
    (tmp_path / "run" / "summary.json").unlink()
    for path in sorted((tmp_path / "run" / "checkpoints").glob("step_*.pt"))[1:]:
        path.unlink()
    resumed = train(compose_config(overrides), tmp_path / "run", resume=True)
    assert resumed["env_steps"] == 512 and resumed["segments"] == 2


def test_ray_without_ray_is_one_clear_error(tmp_path, monkeypatch):
    import sys

    from rltorch.errors import ConfigError

    monkeypatch.setitem(sys.modules, "ray", None)  # as on an install without the ray extra
    cfg = compose_config(["logger=quiet", "experiment=smoke", "collector.backend=ray"])
    with pytest.raises(ConfigError, match=r"collector.backend=ray needs ray"):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()
    monkeypatch.undo()
    uneven = compose_config(
        ["logger=quiet", "experiment=smoke", "collector.backend=ray", "collector.num_workers=3"]
    )
    with pytest.raises(ConfigError, match=r"collector.num_workers \(3\) must divide env.num_envs \(8\)"):
        train(uneven, tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(300)
def test_ray_collects_whole_fetch_episodes_and_syncs_weights(local_ray):
    cfg = compose_config(
        ["logger=quiet", "experiment=fetch_reach", "collector.backend=ray", "collector.num_workers=2"]
        + [
            "collector.cpus_per_worker=1",
            "collector.memory_per_worker=1000000000",
            "algo.exploration.start=0",
        ]
        + ["algo.exploration.random_prob=0"]
    )
    parts = build_parts(cfg, env_seed=0)
    algorithm = parts.algorithm
    collector = build_collector(cfg, parts, random_frames=0)
    try:
        batches = iter(collector)
        first = next(batches)
        assert first.batch_size == torch.Size([2, 1, 50])  # [actors, copies, steps]: one episode each
        first = first.reshape(2, 50)  # one 50-step episode from each actor's copy
        assert first.get(("next", "truncated"))[:, -1].all() and not first.get(("next", "done"))[:, :-1].any()
        assert first.get("observation").dtype == torch.float32
        with torch.no_grad():
            for parameter in algorithm.actor.parameters():
                parameter.add_(0.3 * torch.randn_like(parameter))
            algorithm.network_input.update_stats(first.reshape(-1))
        collector.update_policy_weights_()
        second = next(batches).reshape(-1)
        with torch.no_grad():
            expected = algorithm.eval_policy(second.select("observation", "desired_goal").clone()).get(
                "action"
            )
        assert torch.allclose(second.get("action"), expected, atol=1e-5)
    finally:
        collector.shutdown()
        parts.env.close()


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(300)
def test_ray_run_trains(local_ray, tmp_path):
    """A whole run through the app on a Ray actor, the torch pendulum (two actors, with MuJoCo: the
    Fetch test above; two killed mid-run: tests/test_workers.py)."""
    overrides = ["logger=quiet", "experiment=smoke", "algo=actor_critic_replay", "collector.backend=ray"]
    overrides += ["collector.num_workers=1", "collector.cpus_per_worker=1", "train.total_steps=512"]
    overrides += ["eval.every=0", "eval.episodes=2", "checkpoint.every=0"]
    summary = train(compose_config(overrides), tmp_path / "run")
    assert summary["env_steps"] == 512 and summary["updates"] > 0


EXITS_AFTER_SHUTDOWN = """
import sys
from torchrl.collectors import MultiSyncCollector
from rltorch.algorithms import build_algorithm
from rltorch.training import compose_config
from rltorch.envs.build import build_env, env_info
from rltorch.training.collectors import shutdown_collector

CFG = compose_config(["experiment=smoke", "logger=quiet", "algo=actor_critic_replay"])


def make():
    return build_env(CFG.env, seed=0, discrete=False)


if __name__ == "__main__":
    algorithm = build_algorithm(CFG, env_info(CFG.env, make()))
    collector = MultiSyncCollector([make], algorithm.acting_policy, frames_per_batch=64, total_frames=128)
    for _ in collector:
        pass
    if sys.argv[1] == "shutdown_collector":
        shutdown_collector(collector, 1)
    else:
        collector.shutdown()
    print("exiting", flush=True)
"""


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_process_ends_after_shutdown_collector(tmp_path):
    """TorchRL's ``shutdown`` leaves the weight-sync schemes to ``__del__``, which at interpreter
    exit blocks on a queue thread: the process never ends (with one worker as with several:
    measured, the same script with ``collector.shutdown()`` still hangs after 40 s).
    ``shutdown_collector`` stops them. A cold interpreter: the hang is in its exit."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "collect.py"
    script.write_text(EXITS_AFTER_SHUTDOWN)
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, str(script), "shutdown_collector"],
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and "exiting" in done.stdout, done.stderr[-2000:]


UNGUARDED_SCRIPT = """
from rltorch.training import compose_config, train

cfg = compose_config(["logger=quiet", "experiment=smoke", "algo=actor_critic_replay", "collector.backend=async"])
train(cfg, {run_dir!r})
"""


@pytest.mark.slow
@pytest.mark.subprocess
def test_an_async_run_from_a_script_without_a_main_guard_ends_with_one_clear_error(tmp_path):
    """The worker process imports the calling script again (spawn), so an unguarded ``train`` call
    ran a second training there: the worker died on the run directory's lock and the process hung
    at exit (measured: still running after 45 s). Now the worker exits with one line and the
    learner raises a :class:`ConfigError` that names the guard, and the process ends."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SCRIPT.format(run_dir=str(tmp_path / "run")))
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, str(script)],
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1, done.stderr[-2000:]
    errors = [line for line in done.stderr.splitlines() if "main__" in line]
    assert errors[-1].startswith(
        "rltorch.errors.ConfigError: collector.backend=async: the worker process ended"
    )
    assert errors[0].startswith(
        "collector.backend=async: the worker process re-ran the script"
    )  # the worker's line
    assert done.stderr.count("Traceback") == 1  # the script's own uncaught ConfigError; none from the worker
