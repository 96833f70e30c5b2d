"""Script runs forked from one warm interpreter: the training app is imported once per test worker.

``python scripts/train.py ...`` spends about 5 s importing torch, TensorDict and TorchRL before its
first line of work, and the kill-and-resume, signal and full-disk tests start dozens of such
processes. A multiprocessing forkserver that has imported the app forks each run in milliseconds.
Each run is still a process of its own (its pid takes signals, its exit status is the script's,
rlimits and sessions apply to it alone) that runs the script as ``__main__`` with its argv, cwd
and environment, as ``python SCRIPT ARGS`` would. Tests of what a cold process imports, and of the
installed console commands, start real interpreters instead (``subprocess``).
"""

from __future__ import annotations

import multiprocessing
import os
import resource
import runpy
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import weakref
from pathlib import Path

PRELOAD = [
    "rltorch.cli",
    "rltorch.training.app",
    "rltorch.training.trainer",
    "rltorch.report",
    "matplotlib.pyplot",
]
_CONTEXT = None


def _context():
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = multiprocessing.get_context("forkserver")
        _CONTEXT.set_forkserver_preload(PRELOAD)
    return _CONTEXT


def warm_start_method() -> None:
    """Makes the warm forkserver this process's multiprocessing start method, so TorchRL's
    collector workers started by in-process runs fork from it too (TorchRL follows a start method
    set globally; a run's own process, as the app starts it, spawns its workers)."""
    _context()
    multiprocessing.set_start_method("forkserver", force=True)


def limit_file_size(limit: int) -> None:
    """RLIMIT_FSIZE of ``limit`` bytes, SIGXFSZ ignored: an oversized write fails with EFBIG."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def _run(script, args, cwd, env, stdout, stderr, new_session, preexec) -> None:
    if new_session:
        os.setsid()
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    for fd, path in ((1, stdout), (2, stderr)):
        target = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(target, fd)
        os.close(target)
    if preexec is not None:
        preexec[0](*preexec[1])
    sys.argv = [str(script), *args]
    runpy.run_path(str(script), run_name="__main__")


class ScriptProcess:
    """The part of :class:`subprocess.Popen` the tests use, for a run forked by the server."""

    def __init__(self, process, script, stdout: Path, stderr: Path):
        self._process, self._script, self._stdout, self._stderr = process, str(script), stdout, stderr
        self.pid = process.pid
        weakref.finalize(self, shutil.rmtree, stdout.parent, True)

    @property
    def returncode(self) -> int | None:
        return self._process.exitcode

    def poll(self) -> int | None:
        return None if self._process.is_alive() else self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(self._script, timeout)
        return self._process.exitcode

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        self.wait(timeout)
        return tuple(
            p.read_text(errors="replace") if p.exists() else "" for p in (self._stdout, self._stderr)
        )

    def kill(self) -> None:
        self._process.kill()
        self._process.join(10)


def start(script, *args, cwd, env=None, start_new_session=False, preexec=None) -> ScriptProcess:
    """``python script *args`` in ``cwd`` with ``env`` (default: this process's), forked warm."""
    outputs = Path(tempfile.mkdtemp(prefix="script-"))
    stdout, stderr = outputs / "stdout", outputs / "stderr"
    process = _context().Process(
        target=_run,
        args=(
            str(script),
            list(args),
            str(cwd),
            dict(os.environ if env is None else env),
            str(stdout),
            str(stderr),
            start_new_session,
            preexec,
        ),
    )
    process.start()
    return ScriptProcess(process, script, stdout, stderr)


def run(script, *args, cwd, env=None, timeout: float = 120) -> subprocess.CompletedProcess:
    """:func:`subprocess.run` with ``capture_output=True, text=True`` for a warm-forked run."""
    process = start(script, *args, cwd=cwd, env=env)
    deadline = time.monotonic() + timeout
    try:
        stdout, stderr = process.communicate(timeout=max(0.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        process.kill()
        raise
    return subprocess.CompletedProcess([str(script), *args], process.returncode, stdout, stderr)
