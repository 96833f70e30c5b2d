"""The training loop: ``train(cfg, run_dir) -> summary``, the same for every algorithm.

collect -> (replay) -> algorithm.update -> evaluate / checkpoint / log. A TorchRL ``Collector``
steps the env copies with the algorithm's acting policy; each batch's transitions go into the
algorithm's replay buffer (and ``num_updates`` minibatches are sampled from it) or, for online
learners, are learned from once. Evaluations of the algorithm's ``eval_policy``, checkpoints and
logs run on env-step schedules. The loop knows nothing of the algorithm, the approximator or the
env beyond what :class:`~rltorch.algorithms.base.Algorithm` and :mod:`builders` hand it.

Callable from notebooks and benchmarks: compose the Hydra config with ``compose_config(overrides)``
and call ``train(cfg, "runs/x")``.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from rltorch.algorithms import algorithm_class
from rltorch.algorithms.base import Algorithm
from rltorch.errors import ConfigError
from rltorch.training import checkpoint as ckpt
from rltorch.training.builders import VIDEO_SIZE, EnvInfo, build_env, env_info, parameter_norm
from rltorch.training.config import typed_config, validate_values
from rltorch.training.evaluation import EvalResult, evaluate
from rltorch.training.logging import RunLogger, config_markdown

log = logging.getLogger("rltorch.train")

SUMMARY_FILE = "summary.json"
CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"
LOCK_FILE = ".lock"


@dataclass
class Parts:
    """Everything a run is made of, built from config."""

    env: TransformedEnv
    eval_env: TransformedEnv
    info: EnvInfo
    algorithm: Algorithm
    env_seed: int = 0


def fingerprint(cfg) -> dict[str, object]:
    """The config values that shape a run's saved state: every ``env``, ``approximator`` and
    ``actor`` key, and the algorithm's ``state_keys`` (optimizer kinds, buffer size, update rule...)."""
    from rltorch.training.logging import flatten_config

    cls = algorithm_class(cfg.algo.name)
    parts = {"env": cfg.env, "approximator": cfg.approximator, "actor": cfg.get("actor")}
    flat = {f"algo.{key}": OmegaConf.select(cfg.algo, key) for key in ("name", *cls.state_keys)}
    for group, node in parts.items():
        if node is None:
            flat[group] = None
            continue
        flat.update({f"{group}.{key}": value for key, value in flatten_config(node).items()})
    return {
        key: value if isinstance(value, bool | int | float | str | type(None)) else str(value)
        for key, value in flat.items()
    }


def build_parts(cfg, *, env_seed: int) -> Parts:
    device = cfg.train.device
    cls = algorithm_class(cfg.algo.name)
    kind = {"discrete": cls.discrete_actions, "algorithm": cfg.algo.name, "device": device}
    env = build_env(cfg.env, seed=env_seed, **kind)
    info = env_info(cfg.env, env)
    eval_env = build_env(
        cfg.env,
        num_envs=cfg.eval.episodes,
        seed=cfg.eval.seed,
        kwargs_override=dict(cfg.eval.get("env_kwargs") or {}),
        **kind,
    )
    algorithm = cls(cfg, info).to(device)
    return Parts(env=env, eval_env=eval_env, info=info, algorithm=algorithm, env_seed=int(env_seed))


def build_collector(cfg, parts: Parts, *, random_frames: int):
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

        make_env = functools.partial(build_env, cfg.env, seed=parts.env_seed, **env_kwargs)
        return AsyncCollector(
            make_env,
            algorithm.acting_policy,
            update_at_each_batch=True,
            num_threads=int(cfg.train.num_threads),
            **common,
        )
    return _ray_collector(cfg, parts, env_kwargs, common)


def _ray_collector(cfg, parts: Parts, env_kwargs: dict, common: dict):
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
        # RayCollector stops at total_frames (-1 is no limit elsewhere): the loop stops itself
        **{**common, "init_random_frames": common["init_random_frames"] or 0, "total_frames": 2**62},
    )


def shutdown_collector(collector, num_threads: int) -> None:
    """Stops a TorchRL collector for good: its workers, then its weight-sync schemes, which
    TorchRL's ``shutdown`` leaves to ``__del__`` (at interpreter exit that starts a queue thread
    and the process never ends: ``MultiSyncCollector`` here), then ``num_threads`` torch threads
    again (the multi-process collectors hand their workers' threads back to this process on
    shutdown: 2 instead of 1 made a 13 ms update take 790 ms beside a busy core)."""
    collector.shutdown()
    for scheme in (getattr(collector, "_weight_sync_schemes", None) or {}).values():
        scheme.shutdown()
    torch.set_num_threads(num_threads)


def collection_state(cfg, collector, env: TransformedEnv) -> dict | None:
    """What an exact resume needs besides the algorithm: the local collector's carrier (every
    copy's observation, physical state, step count and trajectory id between two batches; TorchRL's
    ``Collector.state_dict`` leaves it out), the trajectory counter, the env's own state
    (``snapshot()``: its generator and buffers, or every Fetch copy's MuJoCo state) and its
    transforms' state. None where the copies live in other processes (``collector.backend=async |
    ray``) or the env cannot snapshot itself (``gym_pendulum``): such runs restart their copies."""
    base = env.base_env
    if cfg.collector.backend != "local" or not hasattr(base, "snapshot"):
        return None
    return {
        "carrier": collector._carrier.to_dict(),
        "traj_pool": collector._traj_pool.state_dict() if collector.track_traj_ids else None,
        "env": base.snapshot(),
        "transforms": dict(env.transform.state_dict()),
    }


def restore_collection(collector, env: TransformedEnv, state: dict) -> None:
    """Puts :func:`collection_state` back into a freshly built local collector and env."""
    env.base_env.load_snapshot(state["env"])
    env.transform.load_state_dict(state["transforms"])
    carrier = TensorDict(state["carrier"], batch_size=env.batch_size, device=collector._carrier.device)
    missing = set(collector._carrier.keys(True, True)) - set(carrier.keys(True, True))
    if missing:
        raise ConfigError(
            f"the checkpoint's collector state lacks {sorted(map(str, missing))}: it was written by another env"
        )
    collector._carrier.update(carrier)
    if state["traj_pool"] is not None and collector.track_traj_ids:
        collector._traj_pool.load_state_dict(state["traj_pool"])


def check_config(cfg) -> None:
    """Every numeric key against its rule (:func:`validate_values`), then what spans several keys or
    needs torch; each failure is one ConfigError naming the key."""
    validate_values(cfg)
    algo = cfg.algo
    if algo.get("frames_per_batch") is not None and int(algo.frames_per_batch) % int(cfg.env.num_envs):
        raise ConfigError(
            f"algo.frames_per_batch ({algo.frames_per_batch}) must be a positive multiple of env.num_envs "
            f"({cfg.env.num_envs})"
        )
    for group in ("approximator", "actor"):
        node = cfg.get(group)
        if node is not None and node.init == "uniform" and float(node.init_low) > float(node.init_high):
            raise ConfigError(
                f"{group}.init_low ({node.init_low}) must be <= {group}.init_high ({node.init_high})"
            )
    collector = cfg.get("collector")
    if collector is not None and collector.backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError as error:
            raise ConfigError(
                f"collector.backend=ray needs ray (pip install -c constraints.txt -e .[ray]): {error}"
            ) from None
        workers = int(collector.num_workers)
        if int(cfg.env.num_envs) % workers or int(algo.frames_per_batch) % workers:
            raise ConfigError(
                f"collector.num_workers ({workers}) must divide env.num_envs ({cfg.env.num_envs}) and "
                f"algo.frames_per_batch ({algo.frames_per_batch})"
            )
    try:
        device = torch.device(str(cfg.train.device))
    except RuntimeError:
        raise ConfigError(
            f"train.device={cfg.train.device!r} is not a torch device (cpu, cuda, cuda:0, mps)"
        ) from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"train.device={cfg.train.device!r}: this torch build has no CUDA device; use cpu")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"train.device={cfg.train.device!r} is not supported; use cpu or cuda")


@dataclass
class Counters:
    env_steps: int = 0
    updates: int = 0
    episodes: int = 0
    update_credit: float = 0.0
    wall_time_s: float = 0.0  # over all segments of the run (a resumed run adds up)
    eval_wall_time_s: float = 0.0
    segments: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    def step(self, planner: bool) -> int:
        """The x-axis of logs, evaluations and checkpoints: env steps, or a planner's sweeps."""
        return self.updates if planner else self.env_steps


class Run:
    """One run's mutable state and the actions the loop takes on it."""

    def __init__(
        self,
        cfg,
        run_dir: Path,
        parts: Parts,
        logger: RunLogger,
        counters: Counters,
        eval_history: list[dict],
    ):
        self.cfg, self.run_dir, self.parts, self.logger = cfg, run_dir, parts, logger
        self.counters = counters
        self.eval_history = eval_history
        self.segment_start = time.perf_counter()
        self.segment_eval_time = 0.0
        self.planner = bool(parts.algorithm.planner)
        self.rate_clock = (time.perf_counter(), counters.env_steps, counters.updates)
        self.window: dict[str, torch.Tensor] = {}
        self.window_counts: dict[str, int] = {}
        self.last_eval: dict | None = None  # return_mean, return_std, episodes of the newest evaluation
        self.last_eval_step = -1
        # everything due at a checkpoint's step was logged before the checkpoint was written
        self.last_scalars_step = self.last_surfaces_step = self.step if self.step else -1
        key = "updates" if self.planner else "env_steps"
        if eval_history and eval_history[-1][key] == self.step:
            newest = eval_history[-1]
            self.last_eval_step = self.step
            self.last_eval = {key: newest[key] for key in EvalResult.KEYS if key in newest}
        self.diverged: dict | None = None
        self.collector = None  # set by the loop once built
        self.final_collection: dict | None = None
        self.trainable = [p for p in parts.algorithm.parameters() if p.requires_grad]
        shape = parts.env.batch_size
        self.episode_return = torch.zeros(shape)
        self.episode_length = torch.zeros(shape, dtype=torch.long)

    @property
    def step(self) -> int:
        return self.counters.step(self.planner)

    # -- time -----------------------------------------------------------------------------------
    def wall_time(self) -> float:
        return self.counters.wall_time_s + time.perf_counter() - self.segment_start

    def eval_time(self) -> float:
        return self.counters.eval_wall_time_s + self.segment_eval_time

    # -- experience -----------------------------------------------------------------------------
    def record_episodes(self, batch: TensorDictBase) -> list[float]:
        reward = batch.get(("next", "reward")).reshape(*batch.batch_size, -1).sum(-1).float().cpu()
        done = batch.get(("next", "done")).reshape(*batch.batch_size, -1).any(-1).cpu()
        success = batch.get(("next", "is_success"), None)
        if reward.ndim == 1:
            reward, done = reward.unsqueeze(0), done.unsqueeze(0)
        if success is not None:
            success = success.reshape(done.shape).cpu()
            if done.any():
                self.logger.scalars(
                    {"train/success_rate": int(success[done].sum()) / int(done.sum())},
                    self.counters.env_steps,
                )
        finished = []
        for t in range(reward.shape[-1]):
            self.episode_return += reward[..., t]
            self.episode_length += 1
            ended = done[..., t]
            if ended.any():
                finished += self.episode_return[ended].tolist()
                self.logger.scalars(
                    {"train/episode_length": float(self.episode_length[ended].float().mean())},
                    self.counters.env_steps,
                )
                self.episode_return[ended] = 0.0
                self.episode_length[ended] = 0
        self.counters.episodes += len(finished)
        for value in finished:
            self.logger.scalars({"train/episode_return": value}, self.counters.env_steps)
        return finished

    # -- learning -------------------------------------------------------------------------------
    def learn(self, data: TensorDictBase, count: int) -> None:
        """``count`` updates: on replayed minibatches, or (online learners) on ``data`` itself."""
        algorithm = self.parts.algorithm
        buffer = algorithm.replay_buffer
        sums: dict[str, torch.Tensor] = {}
        for _ in range(count):
            stats = algorithm.update(algorithm.prepare(buffer.sample() if buffer is not None else data))
            for key, value in stats.items():
                value = value.detach()
                sums[key] = sums[key] + value if key in sums else value
        self.counters.updates += count
        if count:
            for key, value in sums.items():
                self.window[key] = self.window.get(key, 0.0) + value
                self.window_counts[key] = self.window_counts.get(key, 0) + count
            self.check_finite(sums)

    def check_finite(self, sums: dict[str, torch.Tensor]) -> None:
        """A non-finite loss or parameter ends the run (one sum over all parameters per batch)."""
        bad = [key for key, value in sums.items() if key.startswith("loss_") and not torch.isfinite(value)]
        if not bad and not torch.isfinite(torch.cat([p.detach().reshape(-1) for p in self.trainable]).sum()):
            bad = ["parameters"]
        if bad:
            self.diverged = {
                "env_steps": self.counters.env_steps,
                "updates": self.counters.updates,
                "reason": f"non-finite {', '.join(bad)}",
            }

    # -- logging --------------------------------------------------------------------------------
    def log_scalars(self) -> None:
        if self.step == self.last_scalars_step:
            return
        self.last_scalars_step = self.step
        now, steps0, updates0 = self.rate_clock
        elapsed = max(time.perf_counter() - now, 1e-9)
        step = self.step
        algorithm = self.parts.algorithm
        values = {
            **algorithm.scalars(),
            "charts/env_steps_per_s": (self.counters.env_steps - steps0) / elapsed,
            "charts/updates_per_s": (self.counters.updates - updates0) / elapsed,
        }
        networks = algorithm.networks()
        values["diagnostics/param_norm"] = math.sqrt(sum(parameter_norm(m) ** 2 for m in networks.values()))
        if len(networks) > 1:
            for name, module in networks.items():
                values[f"diagnostics/param_norm_{name}"] = parameter_norm(module)
        for key, value in self.window.items():
            mean = float(value) / self.window_counts[key]
            if key.startswith("loss_"):
                values[f"losses/{key}"] = mean
            elif key.startswith("grad_norm"):
                values[f"diagnostics/{key}"] = mean
            else:
                values[f"values/{key}"] = mean
        self.logger.scalars(values, step)
        self.window, self.window_counts = {}, {}
        self.rate_clock = (time.perf_counter(), step, self.counters.updates)

    def log_surfaces(self) -> None:
        if self.step == self.last_surfaces_step:
            return
        self.last_surfaces_step = self.step
        figure = surface_figure(
            self.parts,
            title=f"{self.parts.info.name}, {'sweep' if self.planner else 'step'} {self.step}",
            device=self.cfg.train.device,
        )
        if figure is not None:
            from rltorch.plots import figure_to_array

            self.logger.image("surfaces/value_policy", figure_to_array(figure), self.step)

    # -- evaluation -----------------------------------------------------------------------------
    def evaluate(self, *, video: bool = False, trajectory: bool = False) -> EvalResult:
        """Greedy episodes on the eval env; ``video`` and ``trajectory`` (also on with video) log the
        first episode's media."""
        start = time.perf_counter()
        render = self.parts.info.state.render if self.parts.info.state is not None else None
        result = evaluate(
            self.parts.eval_env,
            self.parts.algorithm.eval_policy,
            max_steps=self.parts.info.max_steps,
            seed=self.cfg.eval.seed,
            keep_observations=(video or trajectory) and self.parts.info.state is not None,
        )
        step = self.step
        values = {
            "eval/return_mean": result.return_mean,
            "eval/return_std": result.return_std,
            "eval/episode_length": float(result.lengths.float().mean()),
        }
        if result.success_rate is not None:
            values["eval/success_rate"] = result.success_rate
        self.logger.scalars(values, step)
        if result.observations is not None:
            length = int(result.lengths[0])
            states = self.parts.info.state.from_observation(result.observations[0, :length].cpu())
            if video and render is not None:
                self.logger.video("eval/video", render(states), step)
            self.log_trajectory(result, states, length, step)
        elif video and hasattr(self.parts.eval_env.base_env, "render_frames"):
            frames = self.rendered_episode()
            if frames is not None:
                self.logger.video("eval/video", frames, step, fps=25)
        self.segment_eval_time += time.perf_counter() - start
        self.last_eval, self.last_eval_step = result.as_dict(), step
        self.eval_history.append(
            {
                "env_steps": self.counters.env_steps,
                "updates": self.counters.updates,
                "wall_time_s": round(self.wall_time(), 3),
                "train_wall_time_s": round(self.wall_time() - self.eval_time(), 3),
                **result.as_dict(),
            }
        )
        if self.cfg.eval.get("keep_best") and best_eval(self.eval_history) is self.eval_history[-1]:
            self.save_best()
        success = "" if result.success_rate is None else f"  success {result.success_rate:5.2f}"
        self.logger.note(
            f"step {step:>8d}  eval return {result.return_mean:9.2f} +- {result.return_std:7.2f}{success}  "
            f"({result.episodes} episodes, {self.wall_time():6.1f} s)"
        )
        return result

    def log_trajectory(self, result: EvalResult, states: torch.Tensor, length: int, step: int) -> None:
        """``eval/trajectory``: the first evaluation episode's state, the env's own physical state
        where it holds more (the cascade's cart), and the action, against time (deck 000 slide 56)."""
        from rltorch.plots import figure_to_array, trajectory_figure

        info = self.parts.info
        signals = {name: states[:, i].numpy() for i, name in enumerate(info.state.names)}
        if result.states is not None and result.states.shape[-1] != states.shape[-1]:
            physical = result.states[0, :length].cpu().reshape(length, -1)
            base = self.parts.eval_env.base_env
            names = getattr(base, "state_names", None) or getattr(
                getattr(base, "plant", None), "state_names", None
            )
            names = names if names and len(names) == physical.shape[-1] else None
            signals.update(
                {
                    names[i] if names else f"state[{i}]": physical[:, i].numpy()
                    for i in range(physical.shape[-1])
                }
            )
        action = result.actions[0, :length].cpu()
        if info.action_values is not None and not action.dtype.is_floating_point:
            action = info.action_values[action.reshape(length).long()]
        action = action.reshape(length, -1).float()
        signals.update(
            {
                "u" if action.shape[-1] == 1 else f"u[{j}]": action[:, j].numpy()
                for j in range(action.shape[-1])
            }
        )
        dt = getattr(self.parts.eval_env.base_env, "dt", None)
        title = f"{info.name}: evaluation episode 1, {'sweep' if self.planner else 'step'} {step}"
        figure = trajectory_figure(signals, dt=float(dt) if dt else None, title=title)
        self.logger.image("eval/trajectory", figure_to_array(figure), step)

    def rendered_episode(self):
        """Frames [T, 3, H, W] of one deterministic episode on a 1-copy env that renders itself
        (MuJoCo: ``MUJOCO_GL=egl`` offscreen); None, with one notice line, where rendering fails."""
        if getattr(self, "_render_failed", False):
            return None
        cfg_env = self.cfg.env.copy()
        with open_dict(cfg_env):
            cfg_env.kwargs["render_size"] = VIDEO_SIZE
        frames = []
        try:
            env = build_env(
                cfg_env,
                num_envs=1,
                seed=int(self.cfg.eval.seed),
                discrete=self.parts.info.discrete,
                algorithm=self.cfg.algo.name,
                device=self.cfg.train.device,
            )
            try:
                start = env.reset()
                frames.append(env.base_env.render_frames()[0])
                with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
                    env.rollout(
                        self.parts.info.max_steps,
                        self.parts.algorithm.eval_policy,
                        auto_reset=False,
                        tensordict=start,
                        callback=lambda env_, _: frames.append(env_.base_env.render_frames()[0]),
                    )
            finally:
                env.close()
        except Exception as error:  # no OpenGL context here: say so once, keep training
            self._render_failed = True
            self.logger.warn(
                f"eval/video: rendering is not available here ({type(error).__name__}: {error}); no videos"
            )
            return None
        return np.stack(frames).transpose(0, 3, 1, 2).copy()

    # -- checkpoints ----------------------------------------------------------------------------
    def state(self) -> dict:
        parts = self.parts
        counters = Counters(**self.counters.as_dict())
        counters.wall_time_s = self.wall_time()
        counters.eval_wall_time_s = self.eval_time()
        if self.collector is None:
            collection = self.final_collection
        else:
            collection = collection_state(self.cfg, self.collector, parts.env)
        return {
            "counters": counters.as_dict(),
            "fingerprint": fingerprint(self.cfg),
            "algorithm": parts.algorithm.checkpoint_state(),
            "rng": {"torch": torch.get_rng_state()},
            "eval_history": list(self.eval_history),
            "collection": collection,
            "in_progress": {
                "episode_return": self.episode_return.clone(),
                "episode_length": self.episode_length.clone(),
                "window": {key: torch.as_tensor(value) for key, value in self.window.items()},
                "window_counts": dict(self.window_counts),
            },
        }

    def resume_collection(self, state: dict) -> bool:
        """After the collector is built: the copies, the partial episodes, the loss window and
        torch's generator as they were at the checkpoint; False (copies restart fresh, their
        partial episodes are dropped) where the checkpoint holds no collection state."""
        collection = state.get("collection")
        if collection is not None and collection_state(self.cfg, self.collector, self.parts.env) is not None:
            restore_collection(self.collector, self.parts.env, collection)
            progress = state["in_progress"]
            self.episode_return = progress["episode_return"].clone()
            self.episode_length = progress["episode_length"].clone()
            self.window = dict(progress["window"])
            self.window_counts = dict(progress["window_counts"])
            restored = True
        else:
            restored = False
        torch.set_rng_state(state["rng"]["torch"])  # after the collector's construction drew from it
        return restored

    def save_best(self) -> Path:
        """``checkpoints/best.pt``: the networks (no optimizer or replay state) of the newest evaluation."""
        return ckpt.save_checkpoint(
            self.run_dir / CHECKPOINT_DIR / ckpt.BEST_FILE,
            {
                "counters": self.counters.as_dict(),
                "fingerprint": fingerprint(self.cfg),
                "algorithm": {"modules": self.parts.algorithm.state_dict()},
                "rng": {"torch": torch.get_rng_state()},
                "eval": dict(self.eval_history[-1]),
            },
        )

    def save(self) -> Path:
        self.logger.flush()
        directory = self.run_dir / CHECKPOINT_DIR
        path = ckpt.save_checkpoint(ckpt.checkpoint_path(directory, self.step), self.state())
        ckpt.prune_checkpoints(directory, self.cfg.checkpoint.keep)
        return path


def surface_figure(parts: Parts, *, title: str | None = None, device: str = "cpu", points: int = 61):
    """The value (V, or max_u Q) and the policy's action over a 2-D physical state space (deck 000
    slide 55: the critic and actor surfaces).

    None when the env has no 2-D state box or the algorithm no continuous action to show.
    """
    from rltorch.plots import state_grid, value_policy_figure

    space = parts.info.state
    if space is None or space.to_observation is None or space.low.numel() != 2:
        return None
    axis0, axis1, states = state_grid(space.low, space.high, points)
    with torch.no_grad():
        observations = space.to_observation(states).to(device)
        surfaces = parts.algorithm.value_and_action(observations)
    if surfaces is None:
        return None
    value, action = surfaces
    return value_policy_figure(
        axis0,
        axis1,
        value.cpu(),
        action[..., 0].cpu(),
        names=space.names,
        title=title,
        labels=parts.algorithm.surface_labels,
    )


def load_run(run_dir: str | Path, *, best: bool = False) -> tuple[DictConfig, Parts]:
    """A run directory's config and its parts restored from the newest checkpoint (for notebooks);
    ``best``: the best-evaluated policy instead (``checkpoints/best.pt`` of ``eval.keep_best``)."""
    cfg = load_run_config(run_dir)
    directory = Path(run_dir) / CHECKPOINT_DIR
    path = directory / ckpt.BEST_FILE if best else ckpt.latest_checkpoint(directory)
    if path is None or not path.is_file():
        what = f"no {ckpt.BEST_FILE} (was it trained with eval.keep_best=true?)" if best else "no checkpoint"
        raise ConfigError(f"{run_dir} holds {what}")
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    state = ckpt.load_checkpoint(path)
    if best:
        restore_policy(parts, state, path, cfg)
    else:
        restore(parts, state, path, cfg)
    return cfg, parts


def _check_fingerprint(state: dict, path: Path, cfg) -> None:
    saved, current = state["fingerprint"], fingerprint(cfg)
    for key in sorted(set(saved) | set(current)):
        if saved.get(key, "<absent>") != current.get(key, "<absent>"):
            raise ConfigError(
                f"checkpoint {path} belongs to another run: it was written with {key}="
                f"{saved.get(key, '<absent>')!r}, this run has {key}={current.get(key, '<absent>')!r}"
            )


def _mismatch(path: Path, error: Exception) -> ConfigError:
    return ConfigError(
        f"checkpoint {path} does not match this run's config ({type(error).__name__}: "
        f"{str(error).splitlines()[0] if str(error) else ''})"
    )


def restore(parts: Parts, state: dict, path: Path, cfg) -> tuple[Counters, list[dict]]:
    """Loads a checkpoint's state into freshly built parts.

    A checkpoint written under another config (its :func:`fingerprint` differs) is refused
    naming the first differing key; a mismatch found while loading is a ConfigError naming the file.
    """
    _check_fingerprint(state, path, cfg)
    try:
        parts.algorithm.load_checkpoint_state(state["algorithm"])
        torch.set_rng_state(state["rng"]["torch"])
        counters = Counters(**state["counters"])
    except (KeyError, RuntimeError, ValueError, TypeError) as error:
        raise _mismatch(path, error) from None
    return counters, list(state.get("eval_history", []))


def restore_policy(parts: Parts, state: dict, path: Path, cfg) -> dict:
    """Loads a policy file's networks (``best.pt``: modules, no optimizer or replay state) into
    freshly built parts; returns the evaluation it was saved for."""
    _check_fingerprint(state, path, cfg)
    try:
        parts.algorithm.load_state_dict(state["algorithm"]["modules"])
    except (KeyError, RuntimeError, ValueError, TypeError) as error:
        raise _mismatch(path, error) from None
    return dict(state.get("eval", {}))


def eval_score(entry: dict) -> tuple[float, float]:
    """What ``eval.keep_best`` maximises: the success rate where the env has one, then the mean return."""
    success = entry.get("success_rate")
    return (-math.inf if success is None else float(success), float(entry["return_mean"]))


def best_eval(eval_history: list[dict]) -> dict | None:
    """The first evaluation with the highest :func:`eval_score` (NaN returns never win)."""
    best = None
    for entry in eval_history:
        if math.isfinite(entry["return_mean"]) and (best is None or eval_score(entry) > eval_score(best)):
            best = entry
    return best


def _due(step: int, previous: int, every: int) -> bool:
    """True when a multiple of ``every`` lies in (previous, step]."""
    return every > 0 and step // every > previous // every


def _as_config(cfg) -> DictConfig:
    if isinstance(cfg, DictConfig):
        return cfg
    return OmegaConf.structured(cfg)


def load_run_config(run_dir: str | Path) -> DictConfig:
    """The config a run directory was started with (``<run_dir>/config.yaml``), typed by the schemas."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"resume={str(run_dir)!r}: {path} does not exist (not an rltorch run directory)")
    return typed_config(OmegaConf.load(path), str(path))


def write_text_atomic(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a fsynced temp file and a rename; skips an unchanged file."""
    if path.is_file() and path.read_text() == text:
        return
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as file:
        file.write(text)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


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


def train(cfg, run_dir: str | Path, *, resume: bool = False) -> dict:
    """Runs (or, with ``resume``, continues) one training run in ``run_dir``; returns the summary.

    ``run_dir`` receives ``config.yaml``, ``tensorboard/``, ``checkpoints/`` and ``summary.json``.
    A fresh run refuses a directory that already holds one. Divergence (a non-finite loss or
    parameter) ends the run cleanly with ``diverged: true``.
    """
    cfg = _as_config(cfg)
    run_dir = Path(run_dir).absolute()
    checkpoint_dir = run_dir / CHECKPOINT_DIR
    summary_path = run_dir / SUMMARY_FILE
    check_config(cfg)
    if resume and not (run_dir / CONFIG_FILE).is_file():
        raise ConfigError(
            f"resume: {run_dir} holds no rltorch run (no {CONFIG_FILE}); start a new run instead"
        )
    torch.set_num_threads(int(cfg.train.num_threads))

    remove_stale_temp_files(run_dir)
    latest = ckpt.latest_checkpoint(checkpoint_dir)
    state = None
    if resume:
        if summary_path.is_file():
            summary = json.loads(summary_path.read_text())
            log.info("run in %s already finished; nothing to resume", run_dir)
            return summary
        if latest is not None:
            state = ckpt.load_checkpoint(latest)
    elif latest is not None or summary_path.is_file():
        raise ConfigError(f"{run_dir} already holds a run; continue it with resume={run_dir}")

    torch.manual_seed(int(cfg.seed))
    resumed_steps = int(state["counters"]["env_steps"]) if state else 0
    parts = build_parts(cfg, env_seed=int(cfg.seed) + resumed_steps)
    counters, eval_history = Counters(), []
    if state is not None:
        counters, eval_history = restore(parts, state, latest, cfg)
    run_dir.mkdir(parents=True, exist_ok=True)  # only once the config has built: a bad input leaves nothing
    lock = lock_run_directory(run_dir)
    try:
        return _train_locked(cfg, run_dir, state, latest, parts, counters, eval_history, resume)
    finally:
        lock.close()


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


def _train_locked(cfg, run_dir, state, latest, parts, counters, eval_history, resume) -> dict:
    summary_path = run_dir / SUMMARY_FILE
    saved = cfg.copy()
    with open_dict(saved):
        saved.resume = None
    write_text_atomic(run_dir / CONFIG_FILE, OmegaConf.to_yaml(saved))
    counters.segments += 1

    # A resumed run purges what was logged after its checkpoint (everything at the checkpoint's
    # step was written before the checkpoint), a run resumed without one purges everything.
    step = counters.step(parts.algorithm.planner)
    purge_step = (step + 1 if state is not None else 0) if resume else None
    logger = RunLogger(
        run_dir,
        tensorboard=cfg.logger.tensorboard,
        progress=cfg.logger.progress,
        total_steps=int(cfg.algo.max_sweeps if parts.algorithm.planner else cfg.train.total_steps),
        initial_steps=step,
        purge_step=purge_step,
    )
    if step == 0:
        logger.text("config", config_markdown(cfg))
    run = Run(cfg, run_dir, parts, logger, counters, eval_history)
    summary = (_plan if run.planner else _loop)(run, state)
    logger.close()
    write_json_atomic(summary_path, summary)
    return summary


def _loop(run: Run, state: dict | None = None) -> dict:
    cfg, parts, counters = run.cfg, run.parts, run.counters
    algorithm = parts.algorithm
    total_steps = int(cfg.train.total_steps)
    random_frames = max(algorithm.learning_starts - counters.env_steps, 0)
    collector = run.collector = build_collector(cfg, parts, random_frames=random_frames)
    if state is not None:
        exact = run.resume_collection(state)
        log.info("resumed %s at env step %d (update %d)", run.run_dir, counters.env_steps, counters.updates)
        if not exact:
            run.logger.note(
                f"resume: env {parts.info.name!r} with collector.backend={cfg.collector.backend} saves no "
                f"copy state, so the copies restart and their episodes in progress are dropped"
            )
    remote = cfg.collector.backend == "ray"  # the async collector syncs before every batch itself
    stop_return = cfg.train.stop_return
    stop_success = cfg.train.get("stop_success_rate")
    if stop_success is not None and not parts.info.has_success:
        raise ConfigError(
            f"train.stop_success_rate needs an env with a success signal; {parts.info.name!r} has none"
        )
    stopped_early = False
    time_limit = cfg.train.get("time_limit_s")
    every = _schedules(cfg)
    try:
        for batch in collector if counters.env_steps < total_steps else ():
            if batch.ndim > 2:  # RayCollector stacks its actors' batches: [actors, copies, T] -> [copies, T]
                batch = batch.reshape(-1, batch.shape[-1])
            previous = counters.env_steps
            frames = batch.numel()
            counters.env_steps += frames
            algorithm.observe(frames)
            run.record_episodes(batch)
            data = algorithm.transitions(batch)
            if algorithm.replay_buffer is not None:
                algorithm.replay_buffer.extend(data)
            count, counters.update_credit = algorithm.num_updates(
                frames, counters.env_steps, counters.update_credit
            )
            if count:
                run.learn(data, count)
                if remote:
                    collector.update_policy_weights_()
            step = counters.env_steps
            if run.diverged is not None:
                break
            result = _periodic(run, step, previous, every, evaluate=step < total_steps)
            if result is not None:
                if stop_return is not None and result.return_mean >= float(stop_return):
                    stopped_early = True
                if stop_success is not None and result.success_rate >= float(stop_success):
                    stopped_early = True
            if run.logger.bar is not None:
                postfix = {
                    key.split("/")[-1]: f"{value:.2f}"
                    for key, value in algorithm.scalars().items()
                    if key in ("charts/epsilon", "charts/sigma")
                }
                if run.last_eval is not None:
                    postfix["eval"] = f"{run.last_eval['return_mean']:.1f}"
                run.logger.advance(frames, **postfix)
            if time_limit is not None and run.wall_time() >= float(time_limit):
                run.logger.note(f"time limit train.time_limit_s={time_limit} reached at env step {step}")
                stopped_early = True
            if step >= total_steps or stopped_early:
                break
            if _due(step, previous, every["checkpoint.every"]):
                run.save()
        run.final_collection = collection_state(cfg, collector, parts.env)  # for the final checkpoint
        run.collector = None
    finally:
        shutdown_collector(collector, int(cfg.train.num_threads))

    return _finish(run, stopped_early)


def _schedules(cfg) -> dict[str, int]:
    keys = (
        "logger.scalars_every",
        "logger.histograms_every",
        "logger.surfaces_every",
        "logger.video_every",
        "eval.every",
        "checkpoint.every",
    )
    return {key: int(OmegaConf.select(cfg, key)) for key in keys}


def _periodic(
    run: Run, step: int, previous: int, every: dict[str, int], *, evaluate: bool
) -> EvalResult | None:
    """The scalars, histograms, surfaces and evaluation due in (previous, step]; the evaluation's result."""
    if _due(step, previous, every["logger.scalars_every"]):
        run.log_scalars()
    if _due(step, previous, every["logger.histograms_every"]):
        for name, module in run.parts.algorithm.networks().items():
            run.logger.histograms(module, step, prefix=f"params/{name}")
    if _due(step, previous, every["logger.surfaces_every"]):
        eval_start = time.perf_counter()
        run.log_surfaces()
        run.segment_eval_time += time.perf_counter() - eval_start
    if evaluate and _due(step, previous, every["eval.every"]):
        video = bool(run.cfg.logger.video) and _due(step, previous, every["logger.video_every"])
        return run.evaluate(video=video)
    return None


def _plan(run: Run, state: dict | None = None) -> dict:
    """A planner's run (``algo=fuzzy_q_iteration``): sweeps of its model backup where learners
    collect batches, until its ``converged`` or ``algo.max_sweeps``; logs, evaluations and
    checkpoints fall on sweep counts. Resumes from a checkpoint's theta like any run."""
    cfg, counters, algorithm = run.cfg, run.counters, run.parts.algorithm
    if state is not None:
        log.info("resumed %s at sweep %d", run.run_dir, counters.updates)
    max_sweeps = int(cfg.algo.max_sweeps)
    every = _schedules(cfg)
    while counters.updates < max_sweeps and not algorithm.converged:
        previous = counters.updates
        run.learn(None, 1)
        step = counters.updates
        if run.diverged is not None:
            break
        _periodic(run, step, previous, every, evaluate=step < max_sweeps and not algorithm.converged)
        if run.logger.bar is not None:
            run.logger.advance(1, change=f"{float(algorithm.change):.1e}")
        if algorithm.converged or step >= max_sweeps:
            break
        if _due(step, previous, every["checkpoint.every"]):
            run.save()
    if algorithm.converged:
        run.logger.note(
            f"converged after {counters.updates} sweeps (change {float(algorithm.change):.2e} <= algo.tol)"
        )
    else:
        run.logger.note(f"stopped at algo.max_sweeps={max_sweeps} (change {float(algorithm.change):.2e})")
    return _finish(run, False)


def _finish(run: Run, stopped_early: bool) -> dict:
    """The final evaluation, scalars, surfaces and checkpoint (none after divergence); the summary."""
    cfg, counters = run.cfg, run.counters
    if run.diverged is not None:
        message = (
            f"diverged at env step {run.diverged['env_steps']} (update {run.diverged['updates']}): "
            f"{run.diverged['reason']}; stopping"
        )
        run.logger.warn(message)
    final_checkpoint = None
    if run.last_eval is None or run.last_eval_step != run.step:
        run.evaluate(video=bool(cfg.logger.video), trajectory=True)
    if run.diverged is None:
        run.log_scalars()
        run.log_surfaces()
        final_checkpoint = str(run.save())
    wall = run.wall_time()
    eval_wall = run.eval_time()
    return {
        "experiment": cfg.experiment,
        "algo": cfg.algo.name,
        "env": cfg.env.name,
        "approximator": cfg.approximator.name,
        "actor": None if cfg.get("actor") is None else cfg.actor.name,
        "seed": int(cfg.seed),
        "env_steps": counters.env_steps,
        "updates": counters.updates,
        "episodes": counters.episodes,
        "wall_time_s": round(wall, 3),
        "train_wall_time_s": round(wall - eval_wall, 3),
        "eval_wall_time_s": round(eval_wall, 3),
        "eval": dict(run.last_eval),
        "eval_history": run.eval_history,
        "diverged": run.diverged is not None,
        "diverged_at": run.diverged,
        "stopped_early": stopped_early,
        "segments": counters.segments,
        "final_checkpoint": final_checkpoint,
        "best": _best_summary(run),
        "run_dir": str(run.run_dir),
    }


def _best_summary(run: Run) -> dict | None:
    """summary.json's ``best`` under ``eval.keep_best``: the evaluation ``best.pt`` holds (read from
    the file, so it is what a later ``load_run(best=True)`` restores), and its path."""
    path = run.run_dir / CHECKPOINT_DIR / ckpt.BEST_FILE
    if not run.cfg.eval.get("keep_best") or not path.is_file():
        return None
    return {**ckpt.load_checkpoint(path)["eval"], "checkpoint": str(path)}
