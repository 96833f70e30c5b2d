"""Where the env copies are stepped: TorchRL collectors of ``collector.backend``, their shutdown,
and the collection snapshot an exact resume needs.

The only module of the package that reads a TorchRL collector's private state (the carrier, the
trajectory pool and the weight-sync schemes), through :mod:`rltorch.compat`.
"""

from __future__ import annotations

import functools
import multiprocessing
import signal

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType

from rltorch import compat
from rltorch.envs.build import build_env
from rltorch.errors import ConfigError


def build_collector(cfg, parts, *, random_frames: int):
    """The TorchRL collector of ``collector.backend``: ``local`` (a ``Collector`` stepping
    ``parts.env`` with the algorithm's own modules, no weight sync needed), ``async`` (an
    ``AsyncCollector``: one worker process builds the env and collects the next batch while this
    process learns; weights, normaliser and exploration state are sent before every batch) or
    ``ray`` (TorchRL's ``RayCollector``: ``collector.num_workers`` actors on a local or remote Ray
    cluster, each with ``env.num_envs / num_workers`` copies, synchronised batches)."""
    algorithm = parts.algorithm
    common = {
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

        make_env = functools.partial(
            _in_worker, functools.partial(build_env, cfg.env, seed=parts.env_seed, **env_kwargs)
        )
        return AsyncCollector(
            make_env,
            algorithm.acting_policy,
            update_at_each_batch=True,
            num_threads=int(cfg.train.num_threads),
            **common,
        )
    return _ray_collector(cfg, parts, env_kwargs, common)


def _in_worker(make_env, **kwargs):
    """``make_env()``; in a collector worker process, SIGUSR1 and SIGUSR2 are ignored first: a
    scheduler signals every process of the job, and the main process stops the run
    (:mod:`rltorch.training.signals`), shutting the worker down itself."""
    if multiprocessing.parent_process() is not None:
        for signum in (signal.SIGUSR1, signal.SIGUSR2):
            signal.signal(signum, signal.SIG_IGN)
    return make_env(**kwargs)


def _ray_collector(cfg, parts, env_kwargs: dict, common: dict):
    import ray  # check_config made sure it is there
    from torchrl.collectors.distributed import RayCollector

    workers, copies = int(cfg.collector.num_workers), int(cfg.env.num_envs)
    if not ray.is_initialized():
        options = {"include_dashboard": False, "ignore_reinit_error": True, "log_to_driver": False}
        if cfg.collector.ray_address is not None:
            ray.init(address=str(cfg.collector.ray_address), **options)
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
        },
        num_collectors=workers,
        sync=True,
        # RayCollector stops at total_frames (-1 is no limit elsewhere): the trainer stops itself
        **{**common, "init_random_frames": common["init_random_frames"] or 0, "total_frames": 2**62},
    )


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
