"""A run directory: its file names, the one atomic writer of the package, stale temp files, the lock.

Every file a run writes that a later run reads (``config.yaml``, ``summary.json``, checkpoints) goes
through :func:`atomic_write`: a temp file ``.<name>.tmp-<pid>`` in the same directory, fsynced, then
``os.replace``d into place and the directory fsynced, so a kill at any moment leaves the previous
version intact.
"""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
from collections.abc import Callable
from pathlib import Path

from rltorch.errors import ConfigError

SUMMARY_FILE = "summary.json"
CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"
LOCK_FILE = ".lock"
WORKER_LOG = "collector_worker.log"  # async: the worker's stderr; local: the traceback of a failed collection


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
        directory_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(directory_fd)
        finally:
            os.close(directory_fd)
    except (OSError, RuntimeError) as error:  # torch.save reports a failed write as a RuntimeError
        cause = disk_cause(error)
        if cause is None:
            raise
        written = tmp.stat().st_size if tmp.exists() else 0
        raise write_failure(path, cause, needed=max(written, _sibling_size(path))) from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


DISK_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM)


def disk_cause(error: BaseException) -> OSError | None:
    """The OSError (full disk or quota, file size limit, read-only or unwritable) behind ``error`` (itself, or what it was raised from)."""
    seen = 0
    while error is not None and seen < 8:
        if isinstance(error, OSError) and error.errno in DISK_ERRORS:
            return error
        error, seen = error.__cause__ or error.__context__, seen + 1
    return None


def _sibling_size(path: Path) -> int:
    """The size of ``path`` or, where it is new, of the largest file beside it with its suffix."""
    if path.is_file():
        return path.stat().st_size
    sizes = [p.stat().st_size for p in path.parent.glob(f"*{path.suffix}") if p.is_file()]
    return max(sizes, default=0)


def _size(count: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if count < 1024 or unit == "GiB":
            return f"{count:.0f} {unit}" if unit == "bytes" else f"{count:.1f} {unit}"
        count /= 1024
    return f"{count} bytes"


def write_failure(path: Path, error: OSError, *, needed: int = 0) -> ConfigError:
    """One line: the path that could not be written, why, what to free or change, and how to continue."""
    path = Path(path)
    code = error.errno
    directory = next((p for p in path.parents if p.is_dir()), Path("/"))
    if code in (errno.ENOSPC, errno.EDQUOT):
        free = shutil.disk_usage(directory).free
        need = f"at least {_size(needed)}" if needed else "space"
        where = "within your quota" if code == errno.EDQUOT else "on the filesystem"
        remedy = f"free {need} {where} of {directory} ({_size(free)} free now)"
    elif code == errno.EFBIG:
        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        shown = "unlimited" if limit == resource.RLIM_INFINITY else _size(limit)
        remedy = f"raise the file size limit (ulimit -f, now {shown})" + (
            f" above {_size(needed)}" if needed else ""
        )
    else:
        remedy = f"make {directory} writable (or move the run directory and resume it there)"
    run_dir = next((p for p in path.parents if (p / CONFIG_FILE).is_file()), None)
    after = (
        f"then continue with resume={run_dir} (what it wrote before is intact)"
        if run_dir is not None
        else "then start the run again"
    )
    return ConfigError(f"cannot write {path}: {os.strerror(code)}; {remedy}, {after}")


SUMMARY_KEYS = ("env_steps", "eval_history", "wall_time_s")  # what readers of summary.json rely on


def read_run_config(path: Path):
    """A run's ``config.yaml`` as an OmegaConf node; a missing, corrupt or foreign file is one
    ConfigError naming it."""
    from omegaconf import DictConfig, OmegaConf

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{str(path.parent)!r} is not an rltorch run directory: {path} does not exist")
    try:
        loaded = OmegaConf.load(path)
    except Exception as error:
        first = str(error).splitlines()[0] if str(error) else ""
        raise ConfigError(f"{path} is unreadable (not YAML: {type(error).__name__}: {first})") from None
    if not isinstance(loaded, DictConfig) or not all(key in loaded for key in ("algo", "env")):
        raise ConfigError(f"{path} is not an rltorch run config (no algo and env sections)")
    return loaded


def read_summary(path: Path) -> dict:
    """A run's ``summary.json``; a corrupt or foreign file is one ConfigError naming it."""
    path = Path(path)
    try:
        summary = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ConfigError(f"{path} is unreadable (not JSON: {type(error).__name__}: {error})") from None
    missing = [key for key in SUMMARY_KEYS if not isinstance(summary, dict) or key not in summary]
    if missing:
        raise ConfigError(f"{path} is not an rltorch run summary (no {missing[0]!r})")
    return summary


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
