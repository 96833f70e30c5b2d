"""A run directory: its file names, the one atomic writer of the package, stale temp files, the lock.

Every file a run writes that a later run reads (``config.yaml``, ``summary.json``, checkpoints) goes
through :func:`atomic_write`: a temp file ``.<name>.tmp-<pid>`` in the same directory, fsynced, then
``os.replace``d into place and the directory fsynced, so a kill at any moment leaves the previous
version intact.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

from rltorch.errors import ConfigError

SUMMARY_FILE = "summary.json"
CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"
LOCK_FILE = ".lock"


def atomic_write(path: Path, write: Callable, *, binary: bool = True) -> Path:
    """Calls ``write(file)`` on a temp file beside ``path``, fsyncs it and renames it onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb" if binary else "w") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    directory_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory_fd)
    finally:
        os.close(directory_fd)
    return path


def write_text_atomic(path: Path, text: str) -> None:
    """:func:`atomic_write` of ``text``; an unchanged file is left as it is (its mtime too)."""
    if path.is_file() and path.read_text() == text:
        return
    atomic_write(path, lambda file: file.write(text), binary=False)


def write_json_atomic(path: Path, payload: dict) -> None:
    write_text_atomic(path, json.dumps(payload, indent=2))


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temp_files(run_dir: Path) -> None:
    """Deletes ``.<name>.tmp-<pid>`` files (of the run directory and its checkpoints) whose writer
    process is gone: what a kill in the middle of an atomic write leaves behind."""
    for directory in (run_dir, run_dir / CHECKPOINT_DIR):
        if not directory.is_dir():
            continue
        for path in directory.glob(".*.tmp-*"):
            pid = path.name.rsplit(".tmp-", 1)[-1]
            if pid.isdigit() and int(pid) != os.getpid() and _pid_alive(int(pid)):
                continue
            path.unlink(missing_ok=True)


def lock_run_directory(run_dir: Path):
    """An exclusive ``flock`` on ``<run_dir>/.lock`` for the life of the run: a second writer (two
    runs with one ``hydra.run.dir``, two ``resume=`` at once) is refused naming the holder's pid.
    The OS drops the lock when its process dies, so a killed run's lock is simply taken over."""
    import fcntl

    handle = open(run_dir / LOCK_FILE, "a+")  # noqa: SIM115 (held open for the whole run)
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "unknown"
        handle.close()
        raise ConfigError(
            f"{run_dir} is in use by another run (pid {holder}); wait for it or use another directory"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(str(os.getpid()))
    handle.flush()
    return handle
