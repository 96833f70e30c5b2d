"""The training loop: ``train(cfg, run_dir) -> summary`` (approximate Q-learning with replay).

Deck 000 slides 41-44 with TorchRL's parts: a ``Collector`` steps the env copies with the
epsilon-greedy policy; each batch of transitions goes into a uniform ``ReplayBuffer``; then
``updates_per_step * frames`` gradient steps of the objective (the standard update
theta <- theta + alpha [r + gamma max_u' Q(x', u'; theta^-) - Q(x, u; theta)] dQ/dtheta, or the
averaging update) on sampled minibatches, each followed by the target-network update (hard
copy or Polyak). Greedy evaluations, checkpoints and logs run on env-step schedules.

The loop knows nothing of the approximator or the env beyond what :mod:`builders` hands it.
Callable from notebooks and benchmarks: ``train(OmegaConf.structured(Config), "runs/x")`` (with
the groups filled in), or compose the Hydra config with ``compose_config(overrides)``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.objectives import HardUpdate, SoftUpdate

from rltorch.errors import ConfigError
from rltorch.objectives import ApproxQLoss
from rltorch.plots import figure_to_array, state_grid, value_policy_figure
from rltorch.training import checkpoint as ckpt
from rltorch.training.builders import (
    EnvInfo,
    build_env,
    build_exploration,
    build_greedy_policy,
    build_loss,
    build_optimizer,
    build_replay_buffer,
    build_target_updater,
    build_value_network,
    env_info,
    parameter_norm,
)
from rltorch.training.config import (
    APPROXIMATOR_SCHEMAS,
    ApproxQConfig,
    Config,
    EnvConfig,
    LoggerConfig,
)
from rltorch.training.evaluation import EvalResult, evaluate
from rltorch.training.exploration import EpsilonGreedy
from rltorch.training.logging import RunLogger, config_markdown

log = logging.getLogger("rltorch.train")

SUMMARY_FILE = "summary.json"
CONFIG_FILE = "config.yaml"
CHECKPOINT_DIR = "checkpoints"


@dataclass
class Parts:
    """Everything a run is made of, built from config."""

    env: TransformedEnv
    eval_env: TransformedEnv
    info: EnvInfo
    value_network: TensorDictModule
    greedy_policy: TensorDictSequential
    exploration: EpsilonGreedy
    policy: TensorDictSequential
    loss: ApproxQLoss
    optimizer: torch.optim.Optimizer
    target_updater: HardUpdate | SoftUpdate | None
    replay_buffer: ReplayBuffer
    replay_keys: list


def build_parts(cfg, *, env_seed: int) -> Parts:
    device = cfg.train.device
    env = build_env(cfg.env, seed=env_seed, device=device)
    info = env_info(cfg.env, env)
    eval_env = build_env(cfg.env, num_envs=cfg.eval.episodes, seed=cfg.eval.seed, device=device)
    value_network = build_value_network(cfg.approximator, info).to(device)
    greedy_policy = build_greedy_policy(value_network)
    exploration = build_exploration(cfg.algo.exploration, info.num_actions).to(device)
    policy = TensorDictSequential(greedy_policy, exploration)
    loss = build_loss(cfg.algo, value_network)
    in_key = value_network.in_keys[0]
    replay_keys = [
        in_key,
        "action",
        ("next", in_key),
        ("next", "reward"),
        ("next", "terminated"),
        ("next", "done"),
    ]
    if cfg.algo.target == "sarsa":
        replay_keys.append(("next", "action"))
    return Parts(
        env=env,
        eval_env=eval_env,
        info=info,
        value_network=value_network,
        greedy_policy=greedy_policy,
        exploration=exploration,
        policy=policy,
        loss=loss,
        optimizer=build_optimizer(cfg.algo, loss),
        target_updater=build_target_updater(cfg.algo, loss),
        replay_buffer=build_replay_buffer(cfg.algo, device),
        replay_keys=replay_keys,
    )


def _check_schedule(cfg) -> None:
    algo = cfg.algo
    if int(cfg.train.total_steps) < 1:
        raise ConfigError(f"train.total_steps must be >= 1, got {cfg.train.total_steps}")
    if int(algo.frames_per_batch) < 1 or int(algo.frames_per_batch) % int(cfg.env.num_envs):
        raise ConfigError(
            f"algo.frames_per_batch ({algo.frames_per_batch}) must be a positive multiple of env.num_envs "
            f"({cfg.env.num_envs})"
        )
    if float(algo.updates_per_step) < 0 or not math.isfinite(float(algo.updates_per_step)):
        raise ConfigError(f"algo.updates_per_step must be a finite number >= 0, got {algo.updates_per_step}")
    if int(cfg.eval.episodes) < 1:
        raise ConfigError(f"eval.episodes must be >= 1, got {cfg.eval.episodes}")
    for key in (
        "eval.every",
        "checkpoint.every",
        "logger.scalars_every",
        "logger.histograms_every",
        "logger.surfaces_every",
        "logger.video_every",
        "algo.learning_starts",
    ):
        if int(OmegaConf.select(cfg, key)) < 0:
            raise ConfigError(f"{key} must be >= 0, got {OmegaConf.select(cfg, key)}")


# ---------------------------------------------------------------------------------------------
# state that a checkpoint carries


def _replay_state(buffer: ReplayBuffer) -> dict:
    size = len(buffer)
    data = {}
    if size:
        stored = buffer.storage._storage[:size]
        data = {key: value.cpu() for key, value in stored.flatten_keys("/").items(True, True)}
    return {"size": size, "data": data, "writer": dict(buffer._writer.state_dict())}


def _load_replay_state(buffer: ReplayBuffer, state: dict) -> None:
    size = int(state["size"])
    if size:
        data = TensorDict(state["data"], batch_size=[size]).unflatten_keys("/")
        buffer.extend(data)
    buffer._writer.load_state_dict(state["writer"])


def _set_replay_keys(batch: TensorDictBase, keys: list) -> TensorDictBase:
    return batch.select(*keys).reshape(-1)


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
        self.rate_clock = (time.perf_counter(), counters.env_steps, counters.updates)
        self.window: dict[str, torch.Tensor] = {}
        self.window_updates = 0
        self.last_eval: EvalResult | None = None
        self.last_eval_step = -1
        self.diverged: dict | None = None
        self.trainable = [p for p in parts.loss.parameters() if p.requires_grad]
        shape = parts.env.batch_size
        self.episode_return = torch.zeros(shape)
        self.episode_length = torch.zeros(shape, dtype=torch.long)

    # -- time -----------------------------------------------------------------------------------
    def wall_time(self) -> float:
        return self.counters.wall_time_s + time.perf_counter() - self.segment_start

    def eval_time(self) -> float:
        return self.counters.eval_wall_time_s + self.segment_eval_time

    # -- experience -----------------------------------------------------------------------------
    def record_episodes(self, batch: TensorDictBase) -> list[float]:
        reward = batch.get(("next", "reward")).reshape(*batch.batch_size, -1).sum(-1).float().cpu()
        done = batch.get(("next", "done")).reshape(*batch.batch_size, -1).any(-1).cpu()
        if reward.ndim == 1:
            reward, done = reward.unsqueeze(0), done.unsqueeze(0)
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

    def add_next_actions(self, transitions: TensorDictBase) -> None:
        """SARSA's u' for replay: drawn from the current behaviour policy at x' (the on-policy target)."""
        in_key = self.parts.value_network.in_keys[0]
        with torch.no_grad():
            probe = TensorDict({in_key: transitions.get(("next", in_key))}, batch_size=transitions.batch_size)
            self.parts.policy(probe)
        transitions.set(("next", "action"), probe.get("action"))

    # -- learning -------------------------------------------------------------------------------
    def update(self, count: int) -> None:
        parts, algo = self.parts, self.cfg.algo
        grad_clip = algo.grad_clip
        needs_epsilon = algo.target == "expected_sarsa"
        sums: dict[str, torch.Tensor] = {}
        for _ in range(count):
            sample = parts.replay_buffer.sample()
            if needs_epsilon:
                sample.set("epsilon", torch.full(sample.batch_size, parts.exploration.epsilon))
            out = parts.loss(sample)
            loss_terms = {key: value for key, value in out.items() if key.startswith("loss_")}
            total = sum(loss_terms.values())
            parts.optimizer.zero_grad(set_to_none=True)
            total.backward()
            if grad_clip is not None:
                grad_norm = torch.nn.utils.clip_grad_norm_(self.trainable, float(grad_clip))
            else:
                grad_norm = torch.linalg.vector_norm(
                    torch.stack([p.grad.norm() for p in self.trainable if p.grad is not None])
                )
            parts.optimizer.step()
            if parts.target_updater is not None:
                parts.target_updater.step()
            stats = {
                **loss_terms,
                "td_error": out["td_error"],
                "q_mean": out["q_mean"],
                "target_mean": out["target_mean"],
                "grad_norm": grad_norm,
            }
            for key, value in stats.items():
                value = value.detach()
                sums[key] = sums[key] + value if key in sums else value
        self.counters.updates += count
        if count:
            for key, value in sums.items():
                self.window[key] = self.window.get(key, 0.0) + value
            self.window_updates += count
            self.check_finite(sums)

    def check_finite(self, sums: dict[str, torch.Tensor]) -> None:
        bad = [key for key, value in sums.items() if key.startswith("loss_") and not torch.isfinite(value)]
        if not bad and not all(torch.isfinite(p).all() for p in self.trainable):
            bad = ["parameters"]
        if bad:
            self.diverged = {
                "env_steps": self.counters.env_steps,
                "updates": self.counters.updates,
                "reason": f"non-finite {', '.join(bad)}",
            }

    # -- logging --------------------------------------------------------------------------------
    def log_scalars(self) -> None:
        now, steps0, updates0 = self.rate_clock
        elapsed = max(time.perf_counter() - now, 1e-9)
        step = self.counters.env_steps
        values = {
            "charts/epsilon": self.parts.exploration.epsilon,
            "charts/env_steps_per_s": (step - steps0) / elapsed,
            "charts/updates_per_s": (self.counters.updates - updates0) / elapsed,
            "charts/buffer_size": float(len(self.parts.replay_buffer)),
            "diagnostics/param_norm": parameter_norm(self.parts.loss.value_network),
        }
        if self.window_updates:
            for key, value in self.window.items():
                mean = float(value) / self.window_updates
                if key.startswith("loss_"):
                    values[f"losses/{key}"] = mean
                elif key == "grad_norm":
                    values["diagnostics/grad_norm"] = mean
                else:
                    values[f"values/{key}"] = mean
        self.logger.scalars(values, step)
        self.window, self.window_updates = {}, 0
        self.rate_clock = (time.perf_counter(), step, self.counters.updates)

    def log_surfaces(self) -> None:
        figure = surface_figure(
            self.parts,
            title=f"{self.parts.info.name}, step {self.counters.env_steps}",
            device=self.cfg.train.device,
        )
        if figure is not None:
            self.logger.image("surfaces/value_policy", figure_to_array(figure), self.counters.env_steps)

    # -- evaluation -----------------------------------------------------------------------------
    def evaluate(self, *, video: bool = False) -> EvalResult:
        start = time.perf_counter()
        render = self.parts.info.state.render if self.parts.info.state is not None else None
        result = evaluate(
            self.parts.eval_env,
            self.parts.greedy_policy,
            max_steps=self.parts.info.max_steps,
            seed=self.cfg.eval.seed,
            keep_observations=video and render is not None,
        )
        step = self.counters.env_steps
        self.logger.scalars(
            {
                "eval/return_mean": result.return_mean,
                "eval/return_std": result.return_std,
                "eval/episode_length": float(result.lengths.float().mean()),
            },
            step,
        )
        if result.observations is not None:
            length = int(result.lengths[0])
            states = self.parts.info.state.from_observation(result.observations[0, :length].cpu())
            self.logger.video("eval/video", render(states), step)
        self.segment_eval_time += time.perf_counter() - start
        self.last_eval, self.last_eval_step = result, step
        self.eval_history.append(
            {
                "env_steps": step,
                "updates": self.counters.updates,
                "wall_time_s": round(self.wall_time(), 3),
                "train_wall_time_s": round(self.wall_time() - self.eval_time(), 3),
                "return_mean": result.return_mean,
                "return_std": result.return_std,
            }
        )
        self.logger.note(
            f"step {step:>8d}  eval return {result.return_mean:9.2f} +- {result.return_std:7.2f}  "
            f"({result.episodes} episodes, {self.wall_time():6.1f} s)"
        )
        return result

    # -- checkpoints ----------------------------------------------------------------------------
    def state(self) -> dict:
        parts = self.parts
        counters = Counters(**self.counters.as_dict())
        counters.wall_time_s = self.wall_time()
        counters.eval_wall_time_s = self.eval_time()
        return {
            "counters": counters.as_dict(),
            "loss": parts.loss.state_dict(),
            "optimizer": parts.optimizer.state_dict(),
            "exploration": parts.exploration.state_dict(),
            "target_updater": {"counter": int(getattr(parts.target_updater, "counter", 0))},
            "replay": _replay_state(parts.replay_buffer),
            "rng": {"torch": torch.get_rng_state()},
            "eval_history": list(self.eval_history),
        }

    def save(self) -> Path:
        directory = self.run_dir / CHECKPOINT_DIR
        path = ckpt.save_checkpoint(ckpt.checkpoint_path(directory, self.counters.env_steps), self.state())
        ckpt.prune_checkpoints(directory, self.cfg.checkpoint.keep)
        return path


def surface_figure(parts: Parts, *, title: str | None = None, device: str = "cpu", points: int = 61):
    """max_u Q(x, u) and the greedy action over a 2-D physical state space (deck 000 slide 55).

    None when the env has no 2-D state box or no continuous action grid to show.
    """
    info = parts.info
    space = info.state
    if space is None or space.to_observation is None or space.low.numel() != 2 or info.action_values is None:
        return None
    axis0, axis1, states = state_grid(space.low, space.high, points)
    with torch.no_grad():
        observations = space.to_observation(states).to(device)
        q = parts.value_network.module(observations).cpu()
    value, greedy = q.max(-1)
    policy = info.action_values[greedy, 0]
    return value_policy_figure(axis0, axis1, value, policy, names=space.names, title=title)


def load_run(run_dir: str | Path) -> tuple[DictConfig, Parts]:
    """A run directory's config and its parts restored from the newest checkpoint (for notebooks)."""
    cfg = load_run_config(run_dir)
    path = ckpt.latest_checkpoint(Path(run_dir) / CHECKPOINT_DIR)
    if path is None:
        raise ConfigError(f"{run_dir} holds no checkpoint")
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    restore(parts, ckpt.load_checkpoint(path), path)
    return cfg, parts


def restore(parts: Parts, state: dict, path: Path) -> tuple[Counters, list[dict]]:
    """Loads a checkpoint's state into freshly built parts (a mismatch is a ConfigError naming the file)."""
    try:
        parts.loss.load_state_dict(state["loss"])
        parts.optimizer.load_state_dict(state["optimizer"])
        parts.exploration.load_state_dict(state["exploration"])
        if isinstance(parts.target_updater, HardUpdate):
            parts.target_updater.counter = int(state["target_updater"]["counter"])
        _load_replay_state(parts.replay_buffer, state["replay"])
        torch.set_rng_state(state["rng"]["torch"])
        counters = Counters(**state["counters"])
    except (KeyError, RuntimeError, ValueError, TypeError) as error:
        raise ConfigError(
            f"checkpoint {path} does not match this run's config ({type(error).__name__}: "
            f"{str(error).splitlines()[0] if str(error) else ''})"
        ) from None
    return counters, list(state.get("eval_history", []))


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
    loaded = OmegaConf.load(path)
    name = OmegaConf.select(loaded, "approximator.name")
    if name not in APPROXIMATOR_SCHEMAS:
        raise ConfigError(
            f"{path}: approximator.name={name!r} is unknown; available: {sorted(APPROXIMATOR_SCHEMAS)}"
        )
    schema = OmegaConf.structured(
        Config(
            env=EnvConfig(),
            algo=ApproxQConfig(),
            approximator=APPROXIMATOR_SCHEMAS[name](),
            logger=LoggerConfig(),
        )
    )
    try:
        return OmegaConf.merge(schema, loaded)
    except OmegaConfBaseException as error:
        raise ConfigError(f"{path} does not fit the config schema: {str(error).splitlines()[0]}") from None


def write_json_atomic(path: Path, payload: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as file:
        json.dump(payload, file, indent=2)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


def train(cfg, run_dir: str | Path, *, resume: bool = False) -> dict:
    """Runs (or, with ``resume``, continues) one training run in ``run_dir``; returns the summary.

    ``run_dir`` receives ``config.yaml``, ``tensorboard/``, ``checkpoints/`` and ``summary.json``.
    A fresh run refuses a directory that already holds one. Divergence (a non-finite loss or
    parameter) ends the run cleanly with ``diverged: true``.
    """
    cfg = _as_config(cfg)
    run_dir = Path(run_dir).absolute()
    run_dir.mkdir(parents=True, exist_ok=True)
    checkpoint_dir = run_dir / CHECKPOINT_DIR
    summary_path = run_dir / SUMMARY_FILE
    torch.set_num_threads(int(cfg.train.num_threads))
    _check_schedule(cfg)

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
        counters, eval_history = restore(parts, state, latest)
    saved = cfg.copy()
    with open_dict(saved):
        saved.resume = None
    OmegaConf.save(saved, run_dir / CONFIG_FILE)
    counters.segments += 1

    logger = RunLogger(
        run_dir,
        tensorboard=cfg.logger.tensorboard,
        progress=cfg.logger.progress,
        total_steps=int(cfg.train.total_steps),
        initial_steps=counters.env_steps,
    )
    if counters.env_steps == 0:
        logger.text("config", config_markdown(cfg))
    run = Run(cfg, run_dir, parts, logger, counters, eval_history)
    if state is not None:
        log.info("resumed %s at env step %d (update %d)", run_dir, counters.env_steps, counters.updates)
    summary = _loop(run)
    logger.close()
    write_json_atomic(summary_path, summary)
    return summary


def _loop(run: Run) -> dict:
    cfg, parts, counters = run.cfg, run.parts, run.counters
    algo = cfg.algo
    total_steps = int(cfg.train.total_steps)
    random_frames = max(int(algo.learning_starts) - counters.env_steps, 0)
    collector = Collector(
        parts.env,
        parts.policy,
        frames_per_batch=int(algo.frames_per_batch),
        total_frames=-1,
        init_random_frames=random_frames or None,
        exploration_type=ExplorationType.RANDOM,
        device=cfg.train.device,
        auto_register_policy_transforms=False,
    )
    stop_return = cfg.train.stop_return
    stopped_early = False
    try:
        for batch in collector:
            previous = counters.env_steps
            frames = batch.numel()
            counters.env_steps += frames
            parts.exploration.step(frames)
            run.record_episodes(batch)
            transitions = _set_replay_keys(batch, [k for k in parts.replay_keys if k != ("next", "action")])
            if float(algo.reward_scale) != 1.0:
                transitions.set(
                    ("next", "reward"), transitions.get(("next", "reward")) * float(algo.reward_scale)
                )
            if algo.target == "sarsa":
                run.add_next_actions(transitions)
            parts.replay_buffer.extend(transitions)

            if counters.env_steps >= int(algo.learning_starts) and len(parts.replay_buffer) >= int(
                algo.batch_size
            ):
                counters.update_credit += float(algo.updates_per_step) * frames
                count = int(counters.update_credit)
                counters.update_credit -= count
                run.update(count)
                collector.update_policy_weights_()
            step = counters.env_steps
            if run.diverged is not None:
                break
            if _due(step, previous, int(cfg.logger.scalars_every)):
                run.log_scalars()
            if _due(step, previous, int(cfg.logger.histograms_every)):
                run.logger.histograms(parts.loss.value_network, step)
            if _due(step, previous, int(cfg.logger.surfaces_every)):
                eval_start = time.perf_counter()
                run.log_surfaces()
                run.segment_eval_time += time.perf_counter() - eval_start
            if _due(step, previous, int(cfg.eval.every)) and step < total_steps:
                video = bool(cfg.logger.video) and _due(step, previous, int(cfg.logger.video_every))
                result = run.evaluate(video=video)
                if stop_return is not None and result.return_mean >= float(stop_return):
                    stopped_early = True
            postfix = {"eps": f"{parts.exploration.epsilon:.2f}"}
            if run.last_eval is not None:
                postfix["eval"] = f"{run.last_eval.return_mean:.1f}"
            run.logger.advance(frames, **postfix)
            if step >= total_steps or stopped_early:
                break
            if _due(step, previous, int(cfg.checkpoint.every)):
                run.save()
    finally:
        collector.shutdown()

    if run.diverged is not None:
        message = (
            f"diverged at env step {run.diverged['env_steps']} (update {run.diverged['updates']}): "
            f"{run.diverged['reason']}; stopping"
        )
        run.logger.warn(message)
    final_checkpoint = None
    if run.last_eval is None or run.last_eval_step != counters.env_steps:
        run.evaluate(video=bool(cfg.logger.video))
    if run.diverged is None:
        run.log_scalars()
        run.log_surfaces()
        final_checkpoint = str(run.save())
    wall = run.wall_time()
    eval_wall = run.eval_time()
    return {
        "experiment": cfg.experiment,
        "algo": algo.name,
        "env": cfg.env.name,
        "approximator": cfg.approximator.name,
        "seed": int(cfg.seed),
        "env_steps": counters.env_steps,
        "updates": counters.updates,
        "episodes": counters.episodes,
        "wall_time_s": round(wall, 3),
        "train_wall_time_s": round(wall - eval_wall, 3),
        "eval_wall_time_s": round(eval_wall, 3),
        "eval": run.last_eval.as_dict(),
        "eval_history": run.eval_history,
        "diverged": run.diverged is not None,
        "diverged_at": run.diverged,
        "stopped_early": stopped_early,
        "segments": counters.segments,
        "final_checkpoint": final_checkpoint,
        "run_dir": str(run.run_dir),
    }
