"""Workers that die and envs that fail (issue 22 §2): a collector worker killed or raising mid-batch,
a Ray actor killed, a Ray head that is not there, an env returning NaN or overflowing. Each stops
the run with one line naming what failed and how to continue; never a hang, never a traceback;
the checkpoints before it are intact and ``resume=`` continues the run.

The failures are real: SIGKILL of the worker's pid, ``ray.kill`` of an actor, an unstable plant
(``env=lqr`` with ``a = 16``), and an env that raises or returns NaN inside the worker process
(:mod:`faulty_envs`, imported there by name).
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import shutil
import signal
import socket
import time
from pathlib import Path

import pytest

from rltorch.errors import ConfigError
from rltorch.training import checkpoint as ckpt
from rltorch.training import collectors, compose_config, train
from rltorch.training import trainer as trainer_module

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "experiment=smoke",
    "logger=quiet",
    "train.total_steps=384",
    "eval.every=256",
    "eval.episodes=2",
    "checkpoint.every=128",
    "checkpoint.keep=10",
]
ASYNC = [*SMALL, "collector.backend=async"]


def checkpoint_steps(run_dir: Path) -> list[int]:
    return [
        ckpt.load_checkpoint(p)["counters"]["env_steps"]
        for p in ckpt.list_checkpoints(run_dir / "checkpoints")
    ]


def at_step(monkeypatch, steps: int, action) -> None:
    """``action(trainer)`` once the batch ending at env step ``steps`` is learned from."""
    advance = trainer_module.Trainer.advance

    def advanced(self, *args):
        advance(self, *args)
        if self.counters.env_steps == steps:
            action(self)

    monkeypatch.setattr(trainer_module.Trainer, "advance", advanced)


def with_fault(monkeypatch, **fault) -> None:
    """The async worker's env (only there: the collector builds it) gets a :class:`faulty_envs.Fault`."""
    from faulty_envs import faulty_build_env

    monkeypatch.setattr(collectors, "build_env", functools.partial(faulty_build_env, fault=fault))


# --- collector.backend=async ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(120)
def test_a_worker_killed_mid_batch_stops_with_one_error_and_a_checkpoint_and_resume_finishes(
    tmp_path, monkeypatch
):
    """SIGKILL of the worker while it collects the batch after env step 192: the run writes the
    checkpoint of step 192 and stops with one line naming the worker and the signal."""
    run_dir = tmp_path / "run"
    killed = {}

    def kill(trainer):
        killed["pid"] = trainer.collector.procs[0].pid
        os.kill(killed["pid"], signal.SIGKILL)

    at_step(monkeypatch, 192, kill)
    with pytest.raises(ConfigError) as error:
        train(compose_config(ASYNC), run_dir)
    monkeypatch.undo()
    written = ckpt.checkpoint_path(run_dir / "checkpoints", 192)
    assert str(error.value) == (
        f"collector.backend=async: the collector worker (pid {killed['pid']}, env 'pendulum') was killed "
        f"by SIGKILL; checkpoint {written} written, continue with resume={run_dir}"
    )
    assert checkpoint_steps(run_dir) == [128, 192]
    summary = train(compose_config(ASYNC), run_dir, resume=True)
    assert (summary["env_steps"], summary["segments"]) == (384, 2)


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(120)
def test_an_env_raising_in_the_worker_is_one_error_naming_it(tmp_path, monkeypatch, capfd):
    """The worker's env raises at its 28th step (the batch after env step 192): one error naming
    the exception and the checkpoint of step 192; the worker's traceback is in the run directory's
    ``collector_worker.log``, not on the console (the worker inherits this process's stderr, which
    ``capfd`` reads). (Resume after a stop like it: the SIGKILL test.)"""
    run_dir = tmp_path / "run"
    with_fault(monkeypatch, at=28, kind="raise")
    with pytest.raises(ConfigError) as error:
        train(compose_config(ASYNC), run_dir)
    log = run_dir / "collector_worker.log"
    written = ckpt.checkpoint_path(run_dir / "checkpoints", 192)
    assert re.fullmatch(
        rf"collector\.backend=async: the collector worker \(pid \d+, env 'pendulum'\) raised "
        rf"RuntimeError: the simulation became unstable at step 28 \(its traceback: {re.escape(str(log))}\); "
        rf"checkpoint {re.escape(str(written))} written, continue with resume={re.escape(str(run_dir))}",
        str(error.value),
    ), str(error.value)
    assert "Traceback" not in capfd.readouterr().err
    assert "Traceback" in log.read_text()
    assert checkpoint_steps(run_dir) == [128, 192]


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(60)
def test_a_worker_dead_before_the_weights_are_sent_is_found_not_waited_for():
    """TorchRL's weight sync waits for the worker's acknowledgement with no timeout: a worker that
    died before it would hang the run for ever. The wait checks the worker every second."""
    from rltorch.training.collectors import WorkerFailed, build_collector, shutdown_collector
    from rltorch.training.parts import build_parts

    cfg = compose_config(ASYNC)
    parts = build_parts(cfg, env_seed=0)
    collector = build_collector(cfg, parts, random_frames=0)
    try:
        next(iter(collector))
        worker = collector.procs[0]
        os.kill(worker.pid, signal.SIGKILL)
        worker.join(10)
        start = time.monotonic()
        with pytest.raises(WorkerFailed, match="the worker ended while receiving the new weights"):
            collector.update_policy_weights_()
        assert time.monotonic() - start < 5
    finally:
        shutdown_collector(collector, 1)
        parts.env.close()


# --- the env failing ---------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(120)
def test_a_nan_observation_from_the_worker_env_names_the_env_copy_and_step(tmp_path, monkeypatch):
    """NaN in copy 5's observation at the worker env's 28th step (the 4th step of the batch after
    env step 192): one error naming them; nothing after the checkpoint of step 128 is written."""
    run_dir = tmp_path / "run"
    with_fault(monkeypatch, at=28, copy=5, kind="nan")
    with pytest.raises(ConfigError) as error:
        train(compose_config(ASYNC), run_dir)
    assert str(error.value) == (
        "env 'pendulum' returned a non-finite observation (nan) at copy 5 (step 28 of its episode, env step "
        f"224 of the run); stopping, the checkpoints before it are intact (resume={run_dir} continues from "
        "step_0000000128.pt)"
    )
    assert checkpoint_steps(run_dir) == [128]
    assert not (run_dir / "summary.json").exists()


def test_an_unstable_plant_stops_the_run_naming_the_env_copy_and_step(tmp_path):
    """``env=lqr`` with a = 16: x grows 16-fold a step until its cost overflows (-inf), in this process
    (``collector.backend=local``); the checkpoints written before are intact and no later one is."""
    run_dir = tmp_path / "run"
    cfg = compose_config([*SMALL, "env=lqr", "+env.kwargs.a=16.0", "checkpoint.every=64", "eval.every=0"])
    with pytest.raises(ConfigError) as error:
        train(cfg, run_dir)
    found = re.fullmatch(
        r"env 'lqr' returned a non-finite (next\.)?reward \(-inf\)(, [\w.]+ \([-\w.]+\))* at copy (\d) \(step (\d+) "
        rf"of its episode, env step (\d+) of the run\); stopping, the checkpoints before it are intact "
        rf"\(resume={re.escape(str(run_dir))} continues from (step_\d+\.pt)\)",
        str(error.value),
    )
    assert found, str(error.value)
    copy, episode_step, env_step, latest = int(found[3]), int(found[4]), int(found[5]), found[6]
    assert env_step == 8 * episode_step and 0 <= copy < 8  # one episode, 8 copies stepped together
    steps = checkpoint_steps(run_dir)
    assert steps and steps[-1] < env_step and latest == ckpt.checkpoint_path(Path(), steps[-1]).name
    assert not (run_dir / "summary.json").exists()


@pytest.mark.slow
def test_an_env_raising_in_this_process_is_one_error_naming_it(tmp_path, monkeypatch, capsys):
    """``collector.backend=local``: the training env (not the evaluation copy) raises at its 28th step,
    in the batch after env step 192: one error naming the env, the exception and the batch, the
    traceback in the run directory's ``collector_worker.log`` rather than on the console; this
    process's copies stopped mid-batch, so no checkpoint is written after the failure and the one
    of step 128 is what the resumed run (the env healthy again) continues from to the end."""
    from faulty_envs import faulty_build_env

    from rltorch.training import parts

    def training_env_fails(cfg_env, **kwargs):
        if "num_envs" in kwargs:  # the evaluation env
            return parts_build_env(cfg_env, **kwargs)
        return faulty_build_env(cfg_env, fault={"at": 28, "kind": "raise"}, **kwargs)

    parts_build_env = parts.build_env
    monkeypatch.setattr(parts, "build_env", training_env_fails)
    run_dir = tmp_path / "run"
    with pytest.raises(ConfigError) as error:
        train(compose_config(SMALL), run_dir)
    monkeypatch.undo()
    log = run_dir / "collector_worker.log"
    assert str(error.value) == (
        "collector.backend=local: collecting from env 'pendulum' raised RuntimeError: the simulation became "
        f"unstable at step 28 (its traceback: {log}), in the batch after env step 192; stopping, the "
        f"checkpoints before it are intact (resume={run_dir} continues from step_0000000128.pt)"
    )
    assert "Traceback" not in capsys.readouterr().err
    assert "Traceback" in log.read_text() and "faulty_envs.py" in log.read_text()
    assert checkpoint_steps(run_dir) == [128]
    summary = train(compose_config(SMALL), run_dir, resume=True)
    assert (summary["env_steps"], summary["segments"]) == (384, 2)


# --- collector.backend=ray ----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(300)
def test_a_ray_actor_killed_mid_collection_stops_with_one_error_and_a_checkpoint(
    tmp_path, monkeypatch, local_ray
):
    """``ray.kill`` of one of two actors (local Ray, 2 CPUs) after env step 192: the run writes the
    checkpoint of step 192 and stops with one line; the checkpoint resumes (here with
    ``collector.backend=local``, which the checkpoint does not depend on, to spare a second start
    of the actors)."""
    ray = local_ray
    overrides = [*SMALL, "collector.backend=ray", "collector.num_workers=2", "collector.cpus_per_worker=1"]
    overrides += ["collector.memory_per_worker=500000000"]
    run_dir = tmp_path / "run"
    at_step(monkeypatch, 192, lambda trainer: ray.kill(trainer.collector.remote_collectors[0]))
    with pytest.raises(ConfigError) as error:
        train(compose_config(overrides), run_dir)
    monkeypatch.undo()
    written = ckpt.checkpoint_path(run_dir / "checkpoints", 192)
    assert re.fullmatch(
        rf"collector\.backend=ray: a collector actor died \(\w+: [^\n]+\) on the local Ray; checkpoint "
        rf"{re.escape(str(written))} written, continue with resume={re.escape(str(run_dir))}",
        str(error.value),
    ), str(error.value)
    assert checkpoint_steps(run_dir) == [128, 192]
    summary = train(compose_config([*overrides, "collector.backend=local"]), run_dir, resume=True)
    assert (summary["env_steps"], summary["segments"]) == (384, 2)


def test_no_ray_head_at_collector_ray_address_is_one_error_naming_it(tmp_path):
    """Nothing listens at the address: one error at once (``ray.init`` would retry for minutes),
    before the run directory is made."""
    pytest.importorskip("ray")
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"127.0.0.1:{port}"
    cfg = compose_config([*SMALL, "collector.backend=ray", f"collector.ray_address={address}"])
    start = time.monotonic()
    with pytest.raises(ConfigError) as error:
        train(cfg, tmp_path / "run")
    assert time.monotonic() - start < 10
    assert str(error.value) == (
        f"collector.ray_address={address!r}: no Ray head node answers there (Connection refused); start one "
        "(ray start --head) or set collector.ray_address=null for a local Ray"
    )
    assert not (tmp_path / "run").exists()


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def kill_ray_session(temp_dir: str) -> None:
    """SIGKILL every process of the Ray cluster whose files live in ``temp_dir`` (its GCS, raylet,
    agents and workers start their own sessions, so a process group does not reach them)."""
    import psutil

    for process in psutil.process_iter(["cmdline"]):
        if any(temp_dir in part for part in process.info["cmdline"] or ()):
            with contextlib.suppress(psutil.Error):
                process.kill()


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.timeout(240)
def test_the_ray_head_lost_mid_run_is_one_error_naming_collector_ray_address_and_resume_finishes(tmp_path):
    """A Ray head started for this test (its own process group, so no other test's Ray is touched) is
    SIGKILLed once the run has written a checkpoint: the run stops within seconds with one line naming
    ``collector.ray_address`` and the checkpoint it wrote, and ``resume=`` finishes on a local collector."""
    import subprocess
    import sys
    import tempfile

    pytest.importorskip("ray")
    pytest.importorskip("psutil")
    ray_temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # Ray's socket paths must stay under 108 bytes
    port = _free_port()
    address = f"127.0.0.1:{port}"
    ray_cli = Path(sys.executable).with_name("ray")
    head = subprocess.Popen(
        [str(ray_cli), "start", "--head", "--block", f"--port={port}", "--num-cpus=2"]
        + ["--include-dashboard=false", f"--temp-dir={ray_temp}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    run_dir = tmp_path / "run"
    overrides = [
        "experiment=smoke",
        "logger=quiet",
        "algo=actor_critic_replay",
        "train.total_steps=20000",
        "eval.every=0",
        "checkpoint.every=256",
        "checkpoint.keep=100",
        f"hydra.run.dir={run_dir}",
    ]
    try:
        deadline = time.monotonic() + 60
        while True:  # the head accepts connections
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert time.monotonic() < deadline and head.poll() is None, "the Ray head did not start"
            time.sleep(0.5)
        run = subprocess.Popen(
            [sys.executable, str(ROOT / "scripts" / "train.py"), *overrides]
            + ["collector.backend=ray", f"collector.ray_address={address}"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
        )
        while not list((run_dir / "checkpoints").glob("step_*.pt")):
            assert run.poll() is None, run.communicate()
            time.sleep(0.2)
        kill_ray_session(ray_temp)
        killed = time.monotonic()
        _, stderr = run.communicate(timeout=120)
        stopped = time.monotonic() - killed
    finally:
        kill_ray_session(ray_temp)
        head.wait()
        shutil.rmtree(ray_temp, ignore_errors=True)
    assert run.returncode != 0 and stopped < 60
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in stderr, stderr[-3000:]
    match = re.fullmatch(
        rf"error: collector\.backend=ray: (a collector actor died|Ray failed) \(\w+: .*\) on the Ray cluster at "
        rf"collector\.ray_address='{re.escape(address)}'; checkpoint (\S+) written, continue with "
        rf"resume={re.escape(str(run_dir))}",
        errors[0],
    )
    assert match, errors[0]
    written = ckpt.load_checkpoint(Path(match.group(2)))["counters"]["env_steps"]
    assert written > 0 and written == max(checkpoint_steps(run_dir))
    overrides = [o for o in overrides if not o.startswith(("hydra.", "train.total_steps"))]
    summary = train(
        compose_config([*overrides, f"train.total_steps={written + 512}", "collector.backend=local"]),
        run_dir,
        resume=True,
    )
    assert summary["env_steps"] == written + 512 and summary["segments"] == 2
