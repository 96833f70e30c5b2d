"""Where the env copies are stepped: TorchRL collectors of ``collector.backend``, their shutdown,
the collection snapshot an exact resume needs, and what a dead worker or a failing env produces.

A collector worker that dies (killed, or its env raising) ends the run with one line naming the
worker and how it ended (:class:`WorkerFailed`, turned into the stop with a checkpoint by the
trainer); an env returning a non-finite value ends it with one line naming the env, the copy and
the step (:func:`non_finite_output`). Waits on a worker check that it is alive: none blocks on a
dead one.

The only module of the package that reads a TorchRL collector's private state (the carrier, the
trajectory pool and the weight-sync schemes), through :mod:`rltorch.compat`.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import queue
import re
import signal
import socket
import traceback
from collections.abc import Iterator
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.weight_update import SharedMemWeightSyncScheme

from rltorch import compat
from rltorch.envs.build import build_env
from rltorch.errors import ConfigError

LIVENESS_S = 1.0  # a wait on a collector worker checks this often that the worker is alive
SPAWNED_WORKER_MESSAGE = (
    "collector.backend=async: the worker process re-ran the script that calls rltorch.training.train "
    '(Python starts it by importing the script again); call train under `if __name__ == "__main__":`'
)


class WorkerFailed(Exception):
    """A collector worker died (killed, crashed, its env raised) or Ray lost it, or the env of this
    process raised while collecting: one line saying which and how. ``at_boundary``: this process's
    state is at a batch boundary (the batch was collected elsewhere), so the trainer writes the
    boundary's checkpoint; else it stops with the checkpoints before it."""

    def __init__(self, message: str, *, at_boundary: bool = True):
        super().__init__(message)
        self.at_boundary = at_boundary


def build_collector(cfg, parts, *, random_frames: int, worker_log: Path | None = None):
    """The TorchRL collector of ``collector.backend``: ``local`` (a ``Collector`` stepping
    ``parts.env`` with the algorithm's own modules, no weight sync needed), ``async`` (an
    ``AsyncCollector``: one worker process builds the env and collects the next batch while this
    process learns; weights, normaliser and exploration state are sent before every batch; its
    stderr, a traceback included, goes to ``worker_log``) or ``ray`` (TorchRL's ``RayCollector``:
    ``collector.num_workers`` actors on a local or remote Ray cluster, each with
    ``env.num_envs / num_workers`` copies, synchronised batches, the newest weights sent before
    each)."""
    algorithm = parts.algorithm
    common = {
        # a TensorDictModule is what TorchRL's compatibility check would return unchanged; trusting
        # it skips the check's isinstance against torch._dynamo (which would load Dynamo)
        "trust_policy": isinstance(algorithm.acting_policy, TensorDictModuleBase),
        "frames_per_batch": algorithm.frames_per_batch,
        "total_frames": -1,
        "init_random_frames": random_frames or None,
        "exploration_type": ExplorationType.RANDOM,
    }
    backend = cfg.collector.backend
    device = cfg.train.device
    env_kwargs = {"device": device, "discrete": parts.info.discrete, "algorithm": cfg.algo.name}
    if backend == "local":
        return Collector(
            parts.env, algorithm.acting_policy, device=device, auto_register_policy_transforms=False, **common
        )
    if backend == "async":
        from torchrl.collectors import AsyncCollector

        if worker_log is not None:
            worker_log.write_bytes(b"")  # this segment's worker only
        make_env = functools.partial(
            _in_worker,
            functools.partial(build_env, cfg.env, seed=parts.env_seed, **env_kwargs),
            log=None if worker_log is None else str(worker_log),
        )
        weight_sync = WatchedWeightSync()
        try:
            return AsyncCollector(
                make_env,
                algorithm.acting_policy,
                update_at_each_batch=True,
                num_threads=int(cfg.train.num_threads),
                weight_sync_schemes={"policy": weight_sync},
                **common,
            )
        except RuntimeError as error:
            if "failed to initialize" not in str(error):
                raise
            weight_sync.shutdown()  # while the interpreter lives: at exit its queue's thread would hang
            raise ConfigError(
                f"collector.backend=async: the worker process ended while starting ({worker_log} holds its "
                "error, if it got that far); a script that calls rltorch.training.train must call it under "
                '`if __name__ == "__main__":`, since the worker imports the script again'
            ) from None
    return _ray_collector(cfg, parts, env_kwargs, common)


def _in_worker(make_env, log: str | None = None, **kwargs):
    """``make_env()``; in a collector worker process, SIGUSR1 and SIGUSR2 are ignored first (a
    scheduler signals every process of the job, and the main process stops the run
    (:mod:`rltorch.training.signals`), shutting the worker down itself), and its stderr is
    appended to ``log``: a traceback there is named in one line by the main process instead of
    printed beside it."""
    if multiprocessing.parent_process() is not None:
        for signum in (signal.SIGUSR1, signal.SIGUSR2):
            signal.signal(signum, signal.SIG_IGN)
        if log is not None:
            descriptor = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            os.dup2(descriptor, 2)
            os.close(descriptor)
    return make_env(**kwargs)


class WatchedWeightSync(SharedMemWeightSyncScheme):
    """TorchRL's shared-memory weight sync (the async collector's own), whose wait for a worker's
    acknowledgement blocks for ever once that worker is dead: here the wait checks every
    :data:`LIVENESS_S` that the worker's process is alive and raises :class:`WorkerFailed` when
    it is not (``compat.WAIT_FOR_ACK`` is the method overridden)."""

    def _wait_for_ack(self, worker_ids=None, timeout=None) -> None:
        queues = compat.ack_queues(self)
        if worker_ids is None:
            worker_ids = list(queues)
        elif isinstance(worker_ids, int):
            worker_ids = [worker_ids]
        for index in worker_ids:
            while True:
                try:
                    queues[index].get(timeout=LIVENESS_S)
                    break
                except queue.Empty:
                    if self.context.procs[index].exitcode is not None:
                        raise WorkerFailed("the worker ended while receiving the new weights") from None


def watched_batches(cfg, collector, worker_log: Path | None = None) -> Iterator[TensorDictBase]:
    """``iter(collector)``, a worker that died or raised while collecting (or Ray losing an actor
    or its cluster) turned into :class:`WorkerFailed`: one line naming the worker, how it ended
    (the signal that killed it, the exception its env raised) and where its traceback is."""
    batches = iter(collector)
    while True:
        try:
            batch = next(batches)
        except StopIteration:
            return
        except Exception as error:
            failure = worker_failure(cfg, collector, error, worker_log)
            if failure is None:
                raise
            # the local collector's copies stopped in the middle of the batch: no boundary to save
            raise WorkerFailed(failure, at_boundary=cfg.collector.backend != "local") from None
        yield batch


def worker_failure(cfg, collector, error: BaseException, worker_log: Path | None) -> str | None:
    """What ``error``, raised by ``collector``'s iteration, says about its workers in one line; None
    where it is not a worker's failure (a bug: it propagates as it is). In this process
    (``collector.backend=local``) whatever the env or the acting policy raised while collecting
    is that line, its traceback in ``worker_log``."""
    backend = cfg.collector.backend
    if backend == "local":
        if isinstance(error, ConfigError):  # already the one line a bad input gets
            return None
        return f"collector.backend=local: collecting from env {cfg.env.name!r} raised {_saved(error, worker_log)}"
    if backend == "async":
        ended = [process for process in collector.procs if _exitcode(process) is not None]
        if not ended and not isinstance(error, WorkerFailed):
            return None
        how = _how_it_ended(ended[0].exitcode, worker_log) if ended else str(error)
        pid = f"pid {ended[0].pid}, " if ended else ""
        return f"collector.backend=async: the collector worker ({pid}env {cfg.env.name!r}) {how}"
    if backend == "ray":
        import ray

        # TorchRL sends the weights over a gloo process group: a lost actor or head is a closed pair there
        lost_peer = isinstance(error, RuntimeError) and "gloo" in str(error)
        if not (lost_peer or isinstance(error, ray.exceptions.RayError | ConnectionError)):
            return None
        lines = str(error).strip().splitlines() or [""]
        if lost_peer:
            lines[0] = "weight sync: " + re.sub(r"^\[[^\]]*\]\s*", "", lines[0]).split(". ")[0]
        died = lost_peer or isinstance(error, ray.exceptions.RayActorError)
        what = "a collector actor died" if died else "Ray failed"
        address = cfg.collector.ray_address
        where = (
            "the local Ray" if address is None else f"the Ray cluster at collector.ray_address={address!r}"
        )
        return f"collector.backend=ray: {what} ({type(error).__name__}: {lines[0]}) on {where}"
    return None


def _saved(error: BaseException, log: Path | None) -> str:
    """``Type: message`` of ``error``; its traceback written to ``log`` (named) rather than printed."""
    lines = str(error).strip().splitlines()
    what = f"{type(error).__name__}: {lines[0]}" if lines else type(error).__name__
    if log is None:
        return what
    try:
        log.write_text("".join(traceback.format_exception(error)))
    except OSError:
        return what
    return f"{what} (its traceback: {log})"


def _exitcode(process) -> int | None:
    try:
        return process.exitcode
    except ValueError:  # closed: TorchRL closes the workers it stops itself, which did not fail
        return None


def _how_it_ended(exitcode: int, worker_log: Path | None) -> str:
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    raised = _raised(worker_log)
    if raised is not None:
        return f"raised {raised} (its traceback: {worker_log})"
    return f"exited with status {exitcode}" + ("" if worker_log is None else f" (its output: {worker_log})")


def _raised(path: Path | None) -> str | None:
    """The exception line (``RuntimeError: ...``) of the last traceback in ``path``, if any."""
    if path is None or not path.is_file():
        return None
    text = path.read_text(errors="replace")
    start = text.rfind("Traceback (most recent call last):")
    if start < 0:
        return None
    lines = [line for line in text[start:].splitlines()[1:] if line.strip() and not line.startswith(" ")]
    return lines[0].strip() if lines else None


def _ray_collector(cfg, parts, env_kwargs: dict, common: dict):
    import ray  # check_config made sure it is there
    from torchrl.collectors.distributed import RayCollector

    workers, copies = int(cfg.collector.num_workers), int(cfg.env.num_envs)
    if not ray.is_initialized():
        options = {"include_dashboard": False, "ignore_reinit_error": True, "log_to_driver": False}
        if cfg.collector.ray_address is not None:
            address = str(cfg.collector.ray_address)  # check_config found a head node there
            try:
                ray.init(address=address, **options)
            except ConnectionError as error:
                raise ConfigError(_no_ray_head(address, str(error).strip().splitlines()[0])) from None
        else:
            num_cpus = cfg.collector.ray_num_cpus
            ray.init(num_cpus=None if num_cpus is None else int(num_cpus), **options)
    factories = [
        functools.partial(
            build_env, cfg.env, num_envs=copies // workers, seed=parts.env_seed + 7919 * index, **env_kwargs
        )
        for index in range(workers)
    ]
    return RayCollector(
        factories,
        parts.algorithm.acting_policy,
        collector_class=Collector,
        collector_kwargs=[{"auto_register_policy_transforms": False}] * workers,
        remote_configs={
            "num_cpus": float(cfg.collector.cpus_per_worker),
            "memory": int(cfg.collector.memory_per_worker),
            "max_restarts": 0,  # a lost actor stops the run (a restarted one would act with its first weights)
        },
        num_collectors=workers,
        sync=True,
        update_after_each_batch=True,  # the newest weights before every batch
        # RayCollector stops at total_frames (-1 is no limit elsewhere): the trainer stops itself
        **{**common, "init_random_frames": common["init_random_frames"] or 0, "total_frames": 2**62},
    )


def check_ray_address(address: str) -> None:
    """A ConfigError naming ``collector.ray_address`` unless a Ray head node accepts connections
    there within 5 s (``ray.init`` itself retries an absent head for minutes); ``auto`` is left
    to ``ray.init``, which answers at once when no cluster runs here."""
    if address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"collector.ray_address={address!r} is not host:port, ray://host:port or auto")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as error:
        raise ConfigError(_no_ray_head(address, error.strerror or type(error).__name__)) from None


def _no_ray_head(address: str, reason: str) -> str:
    return (
        f"collector.ray_address={address!r}: no Ray head node answers there ({reason}); start one "
        f"(ray start --head) or set collector.ray_address=null for a local Ray"
    )


def non_finite_output(batch: TensorDictBase, env_steps: int) -> str | None:
    """Where the env first returned a non-finite value in a ``[copies, T]`` batch collected after
    ``env_steps``: ``"a non-finite reward (-inf) at copy 3 (step 41 of its episode, env step 1048
    of the run)"``; None where every float it returned (observation, reward, goals: the ``next``
    entries) is finite. One ``isfinite(...).all()`` per entry; where one fails, the earliest bad
    step and its first copy are looked for."""
    outputs = {
        key if isinstance(key, str) else ".".join(key): value.reshape(*batch.shape, -1)
        for key, value in batch.get("next").items(True, True)
        if value.is_floating_point()
    }
    failed = {name: value for name, value in outputs.items() if not bool(torch.isfinite(value).all())}
    if not failed:
        return None
    bad = {name: ~torch.isfinite(value).all(-1) for name, value in failed.items()}  # [copies, T] each
    time = min(int(mask.any(0).nonzero()[0]) for mask in bad.values())
    copy = min(int(mask[:, time].nonzero()[0]) for mask in bad.values() if mask[:, time].any())
    names = [name for name, mask in bad.items() if mask[copy, time]]
    shown = ", ".join(
        f"{name} ({failed[name][copy, time][~torch.isfinite(failed[name][copy, time])][0].item()})"
        for name in names
    )
    episode = ""
    if ("next", "step_count") in batch.keys(True, True):
        count = int(batch.get(("next", "step_count"))[copy, time].reshape(-1)[0])
        episode = f"step {count} of its episode, "
    step = env_steps + (time + 1) * batch.shape[0]
    return f"a non-finite {shown} at copy {copy} ({episode}env step {step} of the run)"


def flatten_batch(batch):
    """RayCollector stacks its actors' batches: [actors, copies, T] -> [copies, T]."""
    return batch.reshape(-1, batch.shape[-1]) if batch.ndim > 2 else batch


def shutdown_collector(collector, num_threads: int) -> None:
    """Stops a TorchRL collector for good: its workers, then its weight-sync schemes, which
    TorchRL's ``shutdown`` leaves to ``__del__`` (at interpreter exit that starts a queue thread
    and the process never ends: ``MultiSyncCollector`` here), then ``num_threads`` torch threads
    again (the multi-process collectors hand their workers' threads back to this process on
    shutdown: 2 instead of 1 made a 13 ms update take 790 ms beside a busy core)."""
    collector.shutdown()
    for scheme in compat.weight_sync_schemes(collector).values():
        scheme.shutdown()
    torch.set_num_threads(num_threads)


def collection_state(cfg, collector, env: TransformedEnv, can_snapshot: bool) -> dict | None:
    """What an exact resume needs besides the algorithm: the local collector's carrier (every
    copy's observation, physical state, step count and trajectory id between two batches; TorchRL's
    ``Collector.state_dict`` leaves it out), the trajectory counter, the env's own state
    (``snapshot()``: its generator and buffers, or every Fetch copy's MuJoCo state) and its
    transforms' state. None where the copies live in other processes (``collector.backend=async |
    ray``) or the env cannot snapshot itself (``gym_pendulum``): such runs restart their copies."""
    if cfg.collector.backend != "local" or not can_snapshot:
        return None
    pool = compat.collector_traj_pool(collector)
    return {
        "carrier": compat.collector_carrier(collector).to_dict(),
        "traj_pool": pool.state_dict() if collector.track_traj_ids else None,
        "env": env.base_env.snapshot(),
        "transforms": dict(env.transform.state_dict()),
    }


def restore_collection(collector, env: TransformedEnv, state: dict) -> None:
    """Puts :func:`collection_state` back into a freshly built local collector and env."""
    env.base_env.load_snapshot(state["env"])
    env.transform.load_state_dict(state["transforms"])
    current = compat.collector_carrier(collector)
    carrier = TensorDict(state["carrier"], batch_size=env.batch_size, device=current.device)
    missing = set(current.keys(True, True)) - set(carrier.keys(True, True))
    if missing:
        raise ConfigError(
            f"the checkpoint's collector state lacks {sorted(map(str, missing))}: it was written by another env"
        )
    current.update(carrier)
    if state["traj_pool"] is not None and collector.track_traj_ids:
        compat.collector_traj_pool(collector).load_state_dict(state["traj_pool"])
