"""``train(cfg, run_dir) -> summary``: check the config, prepare the run directory, build the
parts, run the :class:`~rltorch.training.trainer.Trainer`, write the summary.

Callable from notebooks and benchmarks: compose the Hydra config with ``compose_config(overrides)``
and call ``train(cfg, "runs/x")``.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import sys
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf, open_dict

from rltorch.errors import ConfigError
from rltorch.training import checkpoint as ckpt
from rltorch.training.collectors import SPAWNED_WORKER_MESSAGE, check_ray_address
from rltorch.training.config import validate_values
from rltorch.training.judge import judge_policy
from rltorch.training.logging import RunLogger, config_markdown, flatten_config
from rltorch.training.metrics import Counters
from rltorch.training.parts import build_parts
from rltorch.training.rundir import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    SUMMARY_FILE,
    lock_run_directory,
    remove_stale_temp_files,
    write_json_atomic,
    write_text_atomic,
)
from rltorch.training.signals import StopSignals
from rltorch.training.state import restore
from rltorch.training.trackers import Tracker, check_tracker
from rltorch.training.trainer import Trainer

log = logging.getLogger("rltorch.train")


def check_eval_success(cfg_eval) -> None:
    """``eval.success_from`` belongs to ``eval.success=held`` and lies within ``eval.max_steps``."""
    rule, start = str(cfg_eval.get("success", "last")), int(cfg_eval.get("success_from", 0))
    if rule != "held" and start != 0:
        raise ConfigError(
            f"eval.success_from={start} applies to eval.success=held only (eval.success={rule!r}); "
            "set eval.success=held or eval.success_from=0"
        )
    max_steps = cfg_eval.get("max_steps")
    if rule == "held" and max_steps is not None and start > int(max_steps):
        raise ConfigError(
            f"eval.success_from={start} lies past the end of the eval.max_steps={max_steps}-step episodes"
        )


def check_config(cfg) -> None:
    """Every numeric key and choice against the rule on its field (:func:`validate_values`), then
    what spans several keys or needs torch; each failure is one ConfigError naming the key."""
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
        if collector.ray_address is not None:
            check_ray_address(str(collector.ray_address))
    check_tracker(cfg.logger)
    check_eval_success(cfg.eval)
    judge = cfg.get("judge")
    if judge is not None and int(judge.episodes) > 0:
        if int(judge.seed) == int(cfg.eval.seed):
            raise ConfigError(
                f"judge.seed ({judge.seed}) is eval.seed, which the stopping rule sees; pick another"
            )
        if judge.best and not cfg.eval.get("keep_best"):
            raise ConfigError("judge.best=true judges checkpoints/best.pt, which needs eval.keep_best=true")
    objective = cfg.get("objective")
    if objective and objective.startswith("judged.") and (judge is None or int(judge.episodes) < 1):
        raise ConfigError(f"objective={objective} needs judge.episodes >= 1 (the judged episodes)")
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


def judged(cfg, run_dir: Path, parts, summary: dict) -> dict | None:
    """``judge.episodes`` episodes of the final (or kept, ``judge.best``) policy on unseen starts /
    goals, seeded ``judge.seed``: what ``rltorch-judge`` reports, measured at the run's end."""
    judge = cfg.get("judge")
    if judge is None or int(judge.episodes) < 1 or summary["diverged"]:
        return None
    if judge.best:
        from rltorch.training.state import load_run

        cfg, parts = load_run(run_dir, best=True)
    row = judge_policy(cfg, parts, episodes=int(judge.episodes), seed=int(judge.seed))
    return {**row, "policy": "best.pt" if judge.best else "final"}


def objective_value(summary: dict, objective: str) -> float:
    """The summary value ``objective`` names (``judged.return_mean``, ``eval.success_rate``, ...)."""
    section, key = objective.split(".", 1)
    if summary.get("diverged"):
        log.error("objective=%s: the run diverged; nan (a sweeper records a failed trial)", objective)
        return float("nan")
    value = (summary.get(section) or {}).get(key)
    if value is None:
        raise ConfigError(
            f"objective={objective}: this run's summary has no {objective} "
            f"({'the env reports no success' if key == 'success_rate' else 'nothing was judged'})"
        )
    return float(value)


def _as_config(cfg) -> DictConfig:
    return cfg if isinstance(cfg, DictConfig) else OmegaConf.structured(cfg)


def train(cfg, run_dir: str | Path, *, resume: bool = False) -> dict:
    """Runs (or, with ``resume``, continues) one training run in ``run_dir``; returns the summary.

    ``run_dir`` receives ``config.yaml``, ``tensorboard/``, ``checkpoints/`` and ``summary.json``.
    A fresh run refuses a directory that already holds one. Divergence (a non-finite loss or
    parameter) ends the run cleanly with ``diverged: true``. SIGTERM, SIGUSR1 or SIGUSR2 stop it at
    the next batch boundary with a checkpoint: :class:`~rltorch.training.signals.Preempted`.
    Called while a collector worker process starts (a script without a main guard, re-run by
    the worker), it ends that worker with one line instead of starting a second run there.
    """
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        sys.exit(SPAWNED_WORKER_MESSAGE)
    with StopSignals() as stop:
        return _train(_as_config(cfg), run_dir, resume, stop)


def _train(cfg: DictConfig, run_dir, resume: bool, stop: StopSignals) -> dict:
    run_dir = Path(run_dir).absolute()
    summary_path = run_dir / SUMMARY_FILE
    check_config(cfg)
    if resume and not (run_dir / CONFIG_FILE).is_file():
        raise ConfigError(
            f"resume: {run_dir} holds no rltorch run (no {CONFIG_FILE}); start a new run instead"
        )
    torch.set_num_threads(int(cfg.train.num_threads))

    remove_stale_temp_files(run_dir)
    latest = ckpt.latest_checkpoint(run_dir / CHECKPOINT_DIR)
    state = None
    if resume:
        if summary_path.is_file():
            log.info("run in %s already finished; nothing to resume", run_dir)
            return json.loads(summary_path.read_text())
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
        return _train_locked(cfg, run_dir, state, parts, counters, eval_history, resume, stop)
    finally:
        lock.close()


def _train_locked(
    cfg, run_dir: Path, state, parts, counters: Counters, eval_history, resume: bool, stop: StopSignals
) -> dict:
    saved = cfg.copy()
    with open_dict(saved):
        saved.resume = None
    write_text_atomic(run_dir / CONFIG_FILE, OmegaConf.to_yaml(saved))
    counters.segments += 1

    # A resumed run purges what was logged after its checkpoint (everything at the checkpoint's
    # step was written before the checkpoint), a run resumed without one purges everything.
    algorithm = parts.algorithm
    step = counters.step(algorithm.step_unit)
    tracker = None
    if cfg.logger.get("tracker", "none") != "none":
        tracker = Tracker(cfg, run_dir, resume=resume, flat_config=flatten_config(saved))
    logger = RunLogger(
        run_dir,
        tensorboard=cfg.logger.tensorboard,
        progress=cfg.logger.progress,
        total_steps=algorithm.budget(cfg),
        initial_steps=step,
        purge_step=(step + 1 if state is not None else 0) if resume else None,
        tracker=tracker,
    )
    if step == 0:
        logger.text("config", config_markdown(cfg))
    try:
        summary = Trainer(cfg, run_dir, parts, logger, counters, eval_history, stop).run(state)
    except BaseException:
        if tracker is not None:
            tracker.abandon()
        raise
    summary["judged"] = judged(cfg, run_dir, parts, summary)
    if summary["judged"] is not None:
        values = {f"judged/{key}": summary["judged"][key] for key in ("return_mean", "success_rate")}
        logger.scalars({k: v for k, v in values.items() if v is not None}, counters.step(algorithm.step_unit))
    logger.close()
    write_json_atomic(run_dir / SUMMARY_FILE, summary)
    return summary
