"""Runs that survive a cluster (issue 22): stop signals, submitit's requeue, moved run directories,
full disks and bad files.

A stopped or failed run is resumed and compared with the same seed's uninterrupted run (every
TensorBoard scalar, the evaluations, the counters and the final parameters), as the kill-and-resume
tests of ``test_training.py`` do. Signals are real (``os.kill``); the full disk is a real file size
limit (``RLIMIT_FSIZE``, SIGXFSZ ignored) in a child process.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import script_server
import torch
from test_training import _scalar_values, _without_times, assert_same_parameters

from rltorch.errors import ConfigError
from rltorch.training import checkpoint as ckpt
from rltorch.training import compose_config, train
from rltorch.training import trainer as trainer_module
from rltorch.training.rundir import atomic_write
from rltorch.training.signals import Preempted
from rltorch.training.state import load_run, load_run_config

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "train.py"
RUN = [
    "experiment=smoke",
    "logger.progress=false",
    "logger.video=false",
    "logger.histograms_every=0",
    "logger.surfaces_every=0",
    "logger.scalars_every=128",
    "eval.every=256",
    "checkpoint.every=256",
    "checkpoint.keep=10",
    "env.max_steps=48",
    "train.total_steps=1024",
]
STOPPED = re.compile(
    r"^stopped: (SIG\w+) at step (\d+), checkpoint (\S+) written ([\d.]+) s after the signal; "
    r"continue with resume=(\S+)$"
)
ALGOS = {"approx_q": [], "cacla": ["algo=cacla"]}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Each algorithm's uninterrupted run (computed once): its directory and summary."""
    done = {}

    def get(algo: str):
        if algo not in done:
            run_dir = tmp_path_factory.mktemp(f"reference_{algo}")
            done[algo] = run_dir, train(compose_config([*RUN, *ALGOS[algo]]), run_dir)
        return done[algo]

    return get


def assert_same_run(run_dir: Path, summary: dict, reference) -> None:
    reference_dir, expected = reference
    assert _scalar_values(run_dir) == _scalar_values(reference_dir)
    assert _without_times(summary["eval_history"]) == _without_times(expected["eval_history"])
    for key in ("env_steps", "updates", "episodes", "eval"):
        assert summary[key] == expected[key], key
    assert_same_parameters(summary["final_checkpoint"], expected["final_checkpoint"])


def stop_in_process(
    monkeypatch, run_dir: Path, *, at: int = 704, signum=signal.SIGTERM, cfg=None
) -> Preempted:
    """A run into ``run_dir`` that sends itself ``signum`` while collecting the batch ending at
    env step ``at``; returns the Preempted it stops with."""
    advance = trainer_module.Trainer.advance

    def signalled(self, *args):
        advance(self, *args)
        if self.counters.env_steps == at:
            os.kill(os.getpid(), signum)

    monkeypatch.setattr(trainer_module.Trainer, "advance", signalled)
    with pytest.raises(Preempted) as stop:
        train(cfg if cfg is not None else compose_config(RUN), run_dir)
    monkeypatch.setattr(trainer_module.Trainer, "advance", advance)
    return stop.value


def wait_for_checkpoint(process: script_server.ScriptProcess, run_dir: Path) -> None:
    deadline = time.monotonic() + 90
    while not ckpt.list_checkpoints(run_dir / "checkpoints"):
        assert process.poll() is None and time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.02)


def start_script(*args: str, env=None, **options) -> script_server.ScriptProcess:
    """``python scripts/train.py *args`` as a process of its own, forked warm (:mod:`script_server`)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg", **(env or {})}
    return script_server.start(SCRIPT, *args, cwd=ROOT, env=env, **options)


# --- 1. stop signals and requeue -------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize(
    "algo, signum",
    [("approx_q", signal.SIGTERM), ("cacla", signal.SIGUSR1)],
    ids=["approx_q-TERM", "cacla-USR1"],
)
def test_a_stop_signal_mid_run_writes_a_checkpoint_exits_and_resume_equals_the_uninterrupted_run(
    tmp_path, reference, algo, signum
):
    run_dir = tmp_path / "run"
    process = start_script(*RUN, *ALGOS[algo], f"hydra.run.dir={run_dir}")
    try:
        wait_for_checkpoint(process, run_dir)
        os.kill(process.pid, signum)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr
    stopped = STOPPED.match(stderr.strip().splitlines()[-1])
    assert stopped, stderr
    name, step, path, seconds, resume_dir = stopped.groups()
    assert name == signal.Signals(signum).name and resume_dir == str(run_dir)
    assert 256 <= int(step) < 1024 and float(seconds) < 10
    assert (
        Path(path)
        == ckpt.latest_checkpoint(run_dir / "checkpoints")
        == ckpt.checkpoint_path(run_dir / "checkpoints", int(step))
    )
    assert not (run_dir / "summary.json").exists()
    summary = train(load_run_config(run_dir), run_dir, resume=True)
    assert summary["segments"] == 2
    assert_same_run(run_dir, summary, reference(algo))


FETCH = [
    "logger=quiet",
    "experiment=fetch_reach",
    "approximator.hidden=[64,64]",
    "actor.hidden=[64,64]",
    "train.total_steps=600",
    "eval.every=0",
    "eval.episodes=2",
    "checkpoint.every=300",
]


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.mujoco
def test_sigterm_mid_fetch_reach_her_run_then_resume_equals_the_uninterrupted_run(tmp_path):
    """FetchReach + HER (async worker, MuJoCo state, HER buffer): the stopped run's resume ends with
    the uninterrupted run's updates, evaluation and parameters."""
    run_dir = tmp_path / "run"
    process = start_script(*FETCH, f"hydra.run.dir={run_dir}")
    try:
        wait_for_checkpoint(process, run_dir)
        os.kill(process.pid, signal.SIGTERM)
        _, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signal.SIGTERM, stderr
    stopped = STOPPED.match(stderr.strip().splitlines()[-1])
    assert stopped and int(stopped.group(2)) < 600, stderr
    summary = train(compose_config(FETCH), run_dir, resume=True)
    expected = train(compose_config(FETCH), tmp_path / "reference")
    for key in ("env_steps", "updates", "episodes", "eval"):
        assert summary[key] == expected[key], key
    assert_same_parameters(summary["final_checkpoint"], expected["final_checkpoint"])


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("signum", [signal.SIGUSR1, signal.SIGTERM], ids=["USR1", "TERM"])
def test_a_signal_to_every_process_of_the_job_stops_an_async_collector_run_cleanly(tmp_path, signum):
    """A scheduler signals the whole job: the async collector's worker ignores SIGUSR1 (SIGTERM ends
    it, and the run, which noted the signal, stops as signalled rather than as a dead worker) and
    the main process stops the run with its checkpoint; resume completes it (async copies restart,
    so the values are not compared)."""
    run_dir = tmp_path / "run"
    process = start_script(
        *RUN, "collector.backend=async", f"hydra.run.dir={run_dir}", start_new_session=True
    )
    try:
        wait_for_checkpoint(process, run_dir)
        os.killpg(process.pid, signum)
        _, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr and STOPPED.match(stderr.strip().splitlines()[-1]), stderr
    if signum == signal.SIGUSR1:  # the same checkpoint either way: one resume is enough
        summary = train(load_run_config(run_dir), run_dir, resume=True)
        assert (summary["env_steps"], summary["segments"]) == (1024, 2)


@pytest.mark.slow
@pytest.mark.subprocess
def test_submitit_requeues_a_signalled_job_and_the_requeued_job_continues_its_run_directory(
    tmp_path, reference
):
    """``hydra/launcher=submitit_local`` with submitit's signal set to USR1: the job checkpoints,
    hands the signal to submitit's handler (which requeues it: exit 144, the local controller starts
    it again) and the requeued job resumes the same sweep directory to the uninterrupted values."""
    sweep = tmp_path / "sweep"
    process = start_script(
        "-m",
        "hydra/launcher=submitit_local",
        f"hydra.sweep.dir={sweep}",
        *RUN,
        env={"SUBMITIT_PREEMPT_SIGNAL": "USR1"},
    )
    try:
        wait_for_checkpoint(process, sweep / "0")
        jobs = [pid for pid in os.listdir("/proc") if pid.isdigit() and _is_submitit_job(pid, sweep)]
        assert len(jobs) == 1, jobs
        os.kill(int(jobs[0]), signal.SIGUSR1)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, stdout + stderr
    logs = "".join(p.read_text() for p in (sweep / ".submitit").rglob("*_log.*"))
    assert re.search(r"^stopped: SIGUSR1 at step \d+, checkpoint", logs, re.M), logs
    assert "Requeued job" in logs and "requeued job: continuing the run in" in logs
    summary = json.loads((sweep / "0" / "summary.json").read_text())
    assert summary["segments"] == 2
    assert_same_run(sweep / "0", summary, reference("approx_q"))


def _is_submitit_job(pid: str, sweep: Path) -> bool:
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return b"submitit.core._submit" in command and any(str(sweep).encode() in part for part in command)


def test_the_slurm_preset_sets_the_signal_the_requeue_and_the_time_limit(tmp_path):
    from submitit.slurm.slurm import _make_sbatch_string

    launcher = compose_config(["hydra/launcher=slurm"], return_hydra_config=True).hydra.launcher
    assert launcher.max_num_timeout > 0  # submitit requeues a timed-out job only that many times
    sbatch = _make_sbatch_string(
        command="python -m submitit.core._submit",
        folder=str(tmp_path),
        job_name="rltorch",
        partition="p",
        time=launcher.timeout_min,
        signal_delay_s=launcher.signal_delay_s,
        additional_parameters=dict(launcher.additional_parameters),
    )
    assert "#SBATCH --time=60" in sbatch
    assert "#SBATCH --signal=USR2@120" in sbatch
    assert "#SBATCH --requeue" in sbatch


@pytest.mark.slow
def test_a_second_signal_during_the_checkpoint_write_is_counted_and_the_write_completes(
    tmp_path, monkeypatch, reference
):
    """SIGTERM at env step 704, then SIGTERM and SIGUSR1 again while the checkpoint's bytes are
    half written: the write completes, the previous checkpoint is untouched, no temp file is left."""
    run_dir = tmp_path / "run"
    save, handler = torch.save, signal.getsignal(signal.SIGTERM)
    seen = {}

    def interrupted_save(payload, file, *args, **kwargs):
        if isinstance(payload, dict) and payload.get("counters", {}).get("env_steps") == 704:
            previous = ckpt.checkpoint_path(run_dir / "checkpoints", 512)
            seen["previous"] = previous.read_bytes()
            buffer = io.BytesIO()
            save(payload, buffer)
            data = buffer.getvalue()
            file.write(data[: len(data) // 2])
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGUSR1)
            file.write(data[len(data) // 2 :])
            return None
        return save(payload, file, *args, **kwargs)

    monkeypatch.setattr(torch, "save", interrupted_save)
    stop = stop_in_process(monkeypatch, run_dir)
    monkeypatch.setattr(torch, "save", save)
    assert (stop.name, stop.step, stop.repeats) == ("SIGTERM", 704, 2)
    assert stop.checkpoint == ckpt.checkpoint_path(run_dir / "checkpoints", 704)
    assert ckpt.load_checkpoint(stop.checkpoint)["counters"]["env_steps"] == 704
    assert ckpt.checkpoint_path(run_dir / "checkpoints", 512).read_bytes() == seen["previous"]
    assert not list((run_dir / "checkpoints").glob(".*.tmp-*"))
    assert signal.getsignal(signal.SIGTERM) is handler  # put back
    summary = train(compose_config(RUN), run_dir, resume=True)
    assert_same_run(run_dir, summary, reference("approx_q"))


@pytest.mark.slow
@pytest.mark.subprocess
def test_sigkill_during_the_stop_checkpoint_write_leaves_the_previous_checkpoint(tmp_path, reference):
    """The scheduler's SIGKILL after its grace time lands while the stop checkpoint is half written:
    the newest complete checkpoint stays, the half file is a temp file removed on resume."""
    run_dir = tmp_path / "run"
    driver = tmp_path / "driver.py"
    driver.write_text(
        f"""
import io, os, signal, sys, torch
sys.path.insert(0, {str(ROOT)!r})
from rltorch.training import compose_config, train, trainer
save, advance = torch.save, trainer.Trainer.advance
def signalled(self, *args):
    advance(self, *args)
    if self.counters.env_steps == 704:
        os.kill(os.getpid(), signal.SIGTERM)
def killed_mid_write(payload, file, *args, **kwargs):
    if isinstance(payload, dict) and payload.get("counters", {{}}).get("env_steps") == 704:
        buffer = io.BytesIO()
        save(payload, buffer)
        file.write(buffer.getvalue()[:1000])
        file.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    return save(payload, file, *args, **kwargs)
trainer.Trainer.advance, torch.save = signalled, killed_mid_write
train(compose_config({RUN!r}), {str(run_dir)!r})
"""
    )
    done = script_server.run(driver, cwd=ROOT, timeout=120)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert ckpt.latest_checkpoint(run_dir / "checkpoints") == ckpt.checkpoint_path(
        run_dir / "checkpoints", 512
    )
    assert (
        ckpt.load_checkpoint(ckpt.checkpoint_path(run_dir / "checkpoints", 512))["counters"]["env_steps"]
        == 512
    )
    assert [p.name.split(".tmp-")[0] for p in (run_dir / "checkpoints").glob(".*.tmp-*")] == [
        ".step_0000000704.pt"
    ]
    summary = train(compose_config(RUN), run_dir, resume=True)
    assert not list((run_dir / "checkpoints").glob(".*.tmp-*"))
    assert_same_run(run_dir, summary, reference("approx_q"))


@pytest.mark.slow
def test_a_run_directory_moved_to_another_path_resumes_there_with_other_threads(
    tmp_path, monkeypatch, reference
):
    stop_in_process(monkeypatch, tmp_path / "here", signum=signal.SIGUSR1)
    moved = tmp_path / "elsewhere" / "run"
    shutil.move(tmp_path / "here", moved)
    summary = train(compose_config([*RUN, "train.num_threads=2"]), moved, resume=True)
    assert (
        summary["run_dir"] == str(moved) and Path(summary["final_checkpoint"]).parent == moved / "checkpoints"
    )
    assert summary["segments"] == 2
    assert_same_run(moved, summary, reference("approx_q"))


# --- 3. full disks and bad files ----------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize(
    "limit, extra, failing",
    [
        (1 << 20, [], r"checkpoints/step_0000000768\.pt"),
        (8 << 10, ["logger.histograms_every=64"], r"tensorboard/events\.out\.tfevents\.[^ ]+"),
    ],
    ids=["checkpoint", "tensorboard"],
)
def test_a_write_over_the_file_size_limit_is_one_error_line_and_resume_works_after(
    tmp_path, monkeypatch, reference, limit, extra, failing
):
    """A real EFBIG (RLIMIT_FSIZE) in the resumed segment: one ``error:`` line naming the file and
    the limit to raise, exit 2, the checkpoint and event files written before unchanged; resumed
    without the limit, the run ends with the uninterrupted run's values."""
    run_dir = tmp_path / "run"
    stop_in_process(monkeypatch, run_dir)
    before = {p: p.read_bytes() for p in [*run_dir.glob("checkpoints/*.pt"), *run_dir.glob("tensorboard/*")]}
    process = start_script(f"resume={run_dir}", *extra, preexec=(script_server.limit_file_size, (limit,)))
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 2, stderr
    lines = [line for line in stderr.strip().splitlines() if "[INFO]" not in line]  # torchrl's own log
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    shown = f"{limit / 1024:.1f} KiB" if limit < 1 << 20 else f"{limit / (1 << 20):.1f} MiB"
    assert re.fullmatch(
        rf"error: cannot write {re.escape(str(run_dir))}/{failing}: File too large; raise the file size "
        rf"limit \(ulimit -f, now {re.escape(shown)}\)( above [\d.]+ MiB)?, then continue with "
        rf"resume={re.escape(str(run_dir))} \(what it wrote before is intact\)",
        lines[0],
    ), lines[0]
    assert {p: p.read_bytes() for p in before} == before
    assert not list(run_dir.glob("checkpoints/.*.tmp-*"))
    summary = train(compose_config(RUN), run_dir, resume=True)
    assert_same_run(run_dir, summary, reference("approx_q"))


@contextlib.contextmanager
def small_filesystem(directory: Path, size: str):
    """A tmpfs of ``size`` mounted on ``directory`` (root with mount rights only)."""
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(directory)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"no tmpfs to fill here: {mounted.stderr.decode().strip()}")
    try:
        yield
    finally:
        subprocess.run(["umount", str(directory)], check=True)


@pytest.mark.slow
def test_a_full_disk_is_one_error_naming_what_to_free_and_resume_works_once_space_is_back(
    tmp_path, monkeypatch, reference
):
    """A real ENOSPC: the run directory on a 32 MiB tmpfs, filled to 1 MiB before the resumed
    segment's first checkpoint (3.7 MiB)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    with small_filesystem(disk, "32m"):
        run_dir = disk / "run"
        stop_in_process(monkeypatch, run_dir)
        before = {p: p.read_bytes() for p in run_dir.glob("checkpoints/*.pt")}
        filler = disk / "filler"
        filler.write_bytes(b"\0" * (shutil.disk_usage(disk).free - (1 << 20)))
        with pytest.raises(ConfigError) as error:
            train(compose_config(RUN), run_dir, resume=True)
        target = run_dir / "checkpoints" / "step_0000000768.pt"
        assert re.fullmatch(
            rf"cannot write {re.escape(str(target))}: No space left on device; free at least 3\.7 MiB on the "
            rf"filesystem of {re.escape(str(target.parent))} \([\d.]+ \w+ free now\), then continue with "
            rf"resume={re.escape(str(run_dir))} \(what it wrote before is intact\)",
            str(error.value),
        ), str(error.value)
        assert {p: p.read_bytes() for p in before} == before
        assert not list(run_dir.glob("checkpoints/.*.tmp-*"))
        filler.unlink()
        summary = train(compose_config(RUN), run_dir, resume=True)
        assert_same_run(run_dir, summary, reference("approx_q"))


@pytest.mark.parametrize(
    "code, remedy",
    [
        (errno.ENOSPC, r"free at least 1\.0 KiB on the filesystem of .+ \([\d.]+ \w+ free now\)"),
        (errno.EDQUOT, r"free at least 1\.0 KiB within your quota of .+ \([\d.]+ \w+ free now\)"),
        (errno.EROFS, r"make .+ writable \(or move the run directory and resume it there\)"),
        (errno.EACCES, r"make .+ writable \(or move the run directory and resume it there\)"),
    ],
)
def test_each_disk_error_names_the_file_and_what_to_free(tmp_path, code, remedy):
    (tmp_path / "config.yaml").write_text("algo: {}\n")
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "step_0000000256.pt").write_bytes(b"x" * 1024)
    target = tmp_path / "checkpoints" / "step_0000000512.pt"

    def failing(file):
        raise OSError(code, os.strerror(code))

    with pytest.raises(ConfigError) as error:
        atomic_write(target, failing)
    assert re.fullmatch(
        rf"cannot write {re.escape(str(target))}: {re.escape(os.strerror(code))}; {remedy}, then continue "
        rf"with resume={re.escape(str(tmp_path))} \(what it wrote before is intact\)",
        str(error.value),
    ), str(error.value)
    assert not list(target.parent.glob(".*.tmp-*"))
    with pytest.raises(OSError, match="not a disk error"):
        atomic_write(target, lambda file: (_ for _ in ()).throw(OSError(errno.EIO, "not a disk error")))


@contextlib.contextmanager
def read_only(directory: Path):
    """``directory`` read-only: by its mode, or for root (whom modes do not stop) a read-only bind mount."""
    if os.geteuid() != 0:
        directory.chmod(0o555)
        try:
            yield
        finally:
            directory.chmod(0o755)
        return
    mounted = subprocess.run(["mount", "--bind", str(directory), str(directory)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"root without mount rights: {mounted.stderr.decode().strip()}")
    try:
        subprocess.run(["mount", "-o", "remount,bind,ro", str(directory)], check=True, capture_output=True)
        yield
    finally:
        subprocess.run(["umount", str(directory)], check=True)


@pytest.mark.slow
def test_a_read_only_checkpoint_directory_is_one_error_naming_it_and_resume_works_after(
    tmp_path, monkeypatch, reference
):
    run_dir = tmp_path / "run"
    stop_in_process(monkeypatch, run_dir)
    with read_only(run_dir / "checkpoints"), pytest.raises(ConfigError) as error:
        train(compose_config(RUN), run_dir, resume=True)
    target = run_dir / "checkpoints" / "step_0000000768.pt"
    assert str(error.value) == (
        f"cannot write {target}: {os.strerror(errno.EROFS if os.geteuid() == 0 else errno.EACCES)}; make "
        f"{run_dir / 'checkpoints'} writable (or move the run directory and resume it there), then continue "
        f"with resume={run_dir} (what it wrote before is intact)"
    )
    summary = train(compose_config(RUN), run_dir, resume=True)
    assert_same_run(run_dir, summary, reference("approx_q"))


# --- bad files: load_run and the report ------------------------------------------------------------


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    train(compose_config([*RUN, "train.total_steps=256", "eval.every=128", "algo.buffer_size=1000"]), run_dir)
    return run_dir


def _corrupt(path: Path) -> None:
    path.write_bytes(b"\x00\xff{{: [")


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:1000])


BAD_RUN_FILES = [  # (what is done to a copy of a finished run, the file named, the message)
    pytest.param(
        lambda d: (d / "config.yaml").unlink(),
        "config.yaml",
        r"is not an rltorch run directory: .+ does not exist",
        id="no config.yaml",
    ),
    pytest.param(
        lambda d: _corrupt(d / "config.yaml"),
        "config.yaml",
        r"is unreadable \(not YAML: UnicodeDecodeError",
        id="corrupt config.yaml",
    ),
    pytest.param(
        lambda d: (d / "config.yaml").write_text("model: resnet\n"),
        "config.yaml",
        "is not an rltorch run config",
        id="foreign config.yaml",
    ),
    pytest.param(
        lambda d: (d / "config.yaml").write_text("- 1\n"),
        "config.yaml",
        "is not an rltorch run config",
        id="config.yaml a list",
    ),
    pytest.param(lambda d: shutil.rmtree(d / "checkpoints"), "", "holds no checkpoint", id="no checkpoint"),
    pytest.param(
        lambda d: _truncate(ckpt.latest_checkpoint(d / "checkpoints")),
        "checkpoints/step_",
        r"unreadable \(truncated, corrupt or not an rltorch checkpoint\)",
        id="truncated checkpoint",
    ),
]
BAD_REPORT_FILES = [
    *BAD_RUN_FILES[:4],
    pytest.param(
        lambda d: _corrupt(d / "summary.json"),
        "summary.json",
        r"is unreadable \(not JSON: UnicodeDecodeError",
        id="binary summary.json",
    ),
    pytest.param(
        lambda d: (d / "summary.json").write_text('{"env_st'),
        "summary.json",
        r"is unreadable \(not JSON: JSONDecodeError",
        id="cut summary.json",
    ),
    pytest.param(
        lambda d: (d / "summary.json").write_text('{"accuracy": 1}'),
        "summary.json",
        "is not an rltorch run summary",
        id="foreign summary.json",
    ),
    pytest.param(
        lambda d: (d / "summary.json").write_text("[1]"),
        "summary.json",
        "is not an rltorch run summary",
        id="summary.json a list",
    ),
    pytest.param(
        lambda d: [p.write_bytes(b"garbage" * 100) for p in (d / "tensorboard").glob("events.*")],
        "tensorboard/events.out.tfevents.",
        "is not a readable TensorBoard event file",
        id="corrupt event file",
    ),
]


@pytest.mark.parametrize("damage, named, message", BAD_RUN_FILES)
def test_load_run_on_a_partial_corrupt_or_foreign_directory_is_one_error_naming_the_file(
    tmp_path, finished_run, damage, named, message
):
    run_dir = tmp_path / "copy"
    shutil.copytree(finished_run, run_dir)
    damage(run_dir)
    with pytest.raises(ConfigError) as error:
        load_run(run_dir)
    text = str(error.value)
    assert str(run_dir / named) in text and "\n" not in text, text
    assert re.search(message, text), text


@pytest.mark.parametrize("damage, named, message", BAD_REPORT_FILES)
def test_the_report_on_a_partial_corrupt_or_foreign_directory_is_one_error_naming_the_file(
    tmp_path, finished_run, damage, named, message
):
    from rltorch.report import report

    run_dir = tmp_path / "copy"
    shutil.copytree(finished_run, run_dir)
    damage(run_dir)
    with pytest.raises(ConfigError) as error:
        report([run_dir], tmp_path / "out", reps=50)
    text = str(error.value)
    assert str(run_dir / named) in text and "\n" not in text, text
    assert re.search(message, text), text


@pytest.mark.slow
@pytest.mark.subprocess
def test_report_script_on_a_corrupt_summary_is_one_error_line(tmp_path, finished_run):
    run_dir = tmp_path / "copy"
    shutil.copytree(finished_run, run_dir)
    (run_dir / "summary.json").write_text('{"env_st')
    done = script_server.run(
        ROOT / "scripts" / "report.py", str(run_dir), "--out", str(tmp_path / "out"), cwd=ROOT
    )
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"error: {run_dir}/summary.json is unreadable (not JSON: JSONDecodeError: Unterminated string "
        f"starting at: line 1 column 2 (char 1))"
    ]
