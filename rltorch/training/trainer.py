"""The loop, the same for every algorithm: collect -> observe -> transitions -> extend -> learn -> hooks.

A TorchRL collector steps the env copies with the algorithm's acting policy; each batch's
transitions go into the algorithm's replay buffer (and ``num_updates`` minibatches are sampled from
it) or, for online learners, are learned from once. A planner (``collects = False``) has no
collector: each step is one ``update`` (a sweep of its model backup). The algorithm says its step
unit, its budget and when it is finished; everything periodic is a hook (:mod:`hooks`). The
trainer knows nothing of the algorithm, the approximator or the env beyond the
:class:`~rltorch.algorithms.base.Algorithm` contract and :class:`~rltorch.envs.spec.EnvInfo`.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase

from rltorch.errors import ConfigError
from rltorch.training import checkpoint as ckpt
from rltorch.training.collectors import (
    WorkerFailed,
    build_collector,
    collection_state,
    flatten_batch,
    non_finite_output,
    restore_collection,
    shutdown_collector,
    watched_batches,
)
from rltorch.training.evaluation import EvalResult
from rltorch.training.hooks import POINTS, Evaluate, LogScalars, LogSurfaces, default_hooks
from rltorch.training.logging import RunLogger
from rltorch.training.metrics import (
    Counters,
    EpisodeTracker,
    UpdateWindow,
    non_finite,
    seconds_since_process_start,
)
from rltorch.training.parts import Parts
from rltorch.training.rundir import CHECKPOINT_DIR, WORKER_LOG
from rltorch.training.state import fingerprint

log = logging.getLogger("rltorch.train")


class Trainer:
    """One run's mutable state and its loop."""

    def __init__(
        self, cfg, run_dir: Path, parts: Parts, logger: RunLogger, counters: Counters, eval_history, stop=None
    ):
        self.cfg, self.run_dir, self.parts, self.logger = cfg, run_dir, parts, logger
        self.stop = stop  # a StopSignals: a signal noted there stops the run at the next batch boundary
        self.saved: tuple[int, Path] | None = None  # the step and path of the newest checkpoint written
        self.algorithm = parts.algorithm
        self.counters, self.eval_history = counters, eval_history
        self.unit = self.algorithm.step_unit
        self.budget = self.algorithm.budget(cfg)
        self.segment_start = time.perf_counter()
        self.segment_eval_time = 0.0
        self.episodes = EpisodeTracker(parts.env.batch_size)
        self.window = UpdateWindow()
        self.trainable = [p for p in self.algorithm.parameters() if p.requires_grad]
        self.last_eval: dict | None = None  # return_mean, return_std, episodes of the newest evaluation
        self.last_eval_step = -1
        if eval_history and eval_history[-1][self.unit] == self.step:
            self.last_eval_step = self.step
            self.last_eval = {
                key: eval_history[-1][key] for key in EvalResult.KEYS if key in eval_history[-1]
            }
        self.new_eval: EvalResult | None = None  # this step's evaluation, for the stop rules
        self.diverged: dict | None = None
        self.stopped = False
        self.collector = None
        self.final_collection: dict | None = None
        self.startup_s: float | None = None  # process start to this segment's first env step (or sweep)
        hooks = default_hooks(cfg)
        self.evaluation = next(hook for hook in hooks if isinstance(hook, Evaluate))
        self.hooks = {point: [hook for hook in hooks if hook.point == point] for point in POINTS}

    @property
    def step(self) -> int:
        return self.counters.step(self.unit)

    def call(self, point: str, previous: int | None = None) -> None:
        step = self.step
        for hook in self.hooks[point]:
            hook(self, step, step - 1 if previous is None else previous)

    # -- time -----------------------------------------------------------------------------------
    def wall_time(self) -> float:
        return self.counters.wall_time_s + time.perf_counter() - self.segment_start

    def eval_time(self) -> float:
        return self.counters.eval_wall_time_s + self.segment_eval_time

    # -- the loop -------------------------------------------------------------------------------
    def run(self, state: dict | None = None) -> dict:
        cfg, algorithm, counters = self.cfg, self.algorithm, self.counters
        for hook in (hook for hooks in self.hooks.values() for hook in hooks):
            hook.start(self)
        collector = None
        if algorithm.collects:
            random_frames = max(algorithm.learning_starts - counters.env_steps, 0)
            collector = self.collector = build_collector(
                cfg, self.parts, random_frames=random_frames, worker_log=self.run_dir / WORKER_LOG
            )
        if state is not None:
            log.info("resumed %s at %s %d", self.run_dir, self.unit, self.step)
            if collector is not None and not self.resume_collection(state):
                self.logger.note(
                    f"resume: env {self.parts.info.name!r} with collector.backend={cfg.collector.backend} saves "
                    f"no copy state, so the copies restart and their episodes in progress are dropped"
                )
        self.startup_s = seconds_since_process_start()
        try:
            for batch in self.batches(collector):
                previous = self.step
                self.new_eval = None
                self.advance(batch, collector)
                if self.diverged is not None:
                    break
                self.call("post_steps", previous)
                self.call("post_steps_log", previous)
                if self.step >= self.budget or self.stopped or algorithm.finished:
                    break
                self.call("save", previous)
                if self.stop is not None and self.stop.signum is not None:
                    raise self.preempt()
            if collector is not None:
                self.final_collection = self.collection_state(collector)  # for the final checkpoint
            self.collector = None
        except WorkerFailed as failure:
            if self.stop is not None and self.stop.signum is not None:
                raise self.preempt() from None  # a scheduler's signal to the whole job ended the worker too
            if not failure.at_boundary:
                raise ConfigError(
                    f"{failure}, in the batch after env step {counters.env_steps}; stopping, {self.last_good()}"
                ) from None
            raise ConfigError(f"{failure}; {self.stop_checkpoint()}") from None
        finally:
            if collector is not None:
                shutdown_collector(collector, int(cfg.train.num_threads))
        note = algorithm.finish_note(self.step, self.budget)
        if note and self.diverged is None:
            self.logger.note(note)
        return self.finish()

    def batches(self, collector):
        if collector is not None:
            return (
                watched_batches(self.cfg, collector, self.run_dir / WORKER_LOG)
                if self.step < self.budget
                else iter(())
            )
        return self._sweeps()

    def _sweeps(self):
        while self.step < self.budget and not self.algorithm.finished:
            yield None

    def advance(self, batch: TensorDictBase | None, collector) -> None:
        """One collector batch (counted, recorded, stored, learned from), or one planner sweep."""
        algorithm, counters = self.algorithm, self.counters
        if batch is None:
            self.learn(None, 1)
            return
        batch = flatten_batch(batch)
        bad = non_finite_output(batch, counters.env_steps)
        if bad is not None:
            raise ConfigError(f"env {self.parts.info.name!r} returned {bad}; stopping, {self.last_good()}")
        frames = batch.numel()
        counters.env_steps += frames
        algorithm.observe(frames, counters.env_steps)
        counters.episodes += len(self.episodes.record(batch, self.logger, counters.env_steps))
        data = algorithm.transitions(batch)
        if algorithm.replay_buffer is not None:
            algorithm.replay_buffer.extend(data)
        count, counters.update_credit = algorithm.num_updates(
            frames, counters.env_steps, counters.update_credit
        )
        if count:
            self.learn(data, count)  # the async and Ray collectors send the new weights before the next batch

    def learn(self, data: TensorDictBase | None, count: int) -> None:
        """``count`` updates: on replayed minibatches, or (online learners, planners) on ``data`` itself."""
        algorithm = self.algorithm
        buffer = algorithm.replay_buffer
        sums: dict[str, torch.Tensor] = {}
        for _ in range(count):
            batch = algorithm.prepare(buffer.sample() if buffer is not None else data)
            with algorithm.update_precision():
                stats = algorithm.update(batch)
            for key, value in stats.items():
                value = value.detach()
                sums[key] = sums[key] + value if key in sums else value
        self.counters.updates += count
        if count:
            self.window.add(sums, count)
            bad = non_finite(sums, self.trainable)
            if bad:
                self.diverged = {
                    "env_steps": self.counters.env_steps,
                    "updates": self.counters.updates,
                    "reason": f"non-finite {', '.join(bad)}",
                }

    def evaluate(self, *, video: bool = False, trajectory: bool = False) -> EvalResult:
        return self.evaluation.run(self, video=video, trajectory=trajectory)

    # -- checkpoints ----------------------------------------------------------------------------
    def collection_state(self, collector) -> dict | None:
        return collection_state(self.cfg, collector, self.parts.env, self.parts.info.can_snapshot)

    def state(self) -> dict:
        counters = Counters(**self.counters.as_dict())
        counters.wall_time_s = self.wall_time()
        counters.eval_wall_time_s = self.eval_time()
        collection = (
            self.final_collection if self.collector is None else self.collection_state(self.collector)
        )
        return {
            "counters": counters.as_dict(),
            "fingerprint": fingerprint(self.cfg),
            "algorithm": self.algorithm.checkpoint_state(),
            "rng": {"torch": torch.get_rng_state()},
            "eval_history": list(self.eval_history),
            "collection": collection,
            "in_progress": {**self.episodes.state_dict(), **self.window.state_dict()},
        }

    def resume_collection(self, state: dict) -> bool:
        """After the collector is built: the copies, the partial episodes, the loss window and
        torch's generator as they were at the checkpoint; False (copies restart fresh, their
        partial episodes are dropped) where the checkpoint holds no collection state."""
        collection = state.get("collection")
        restored = collection is not None and self.collection_state(self.collector) is not None
        if restored:
            restore_collection(self.collector, self.parts.env, collection)
            self.episodes.load_state_dict(state["in_progress"])
            self.window.load_state_dict(state["in_progress"])
        torch.set_rng_state(state["rng"]["torch"])  # after the collector's construction drew from it
        return restored

    def save_best(self) -> Path:
        """``checkpoints/best.pt``: the networks (no optimizer or replay state) of the newest evaluation."""
        return ckpt.save_checkpoint(
            self.run_dir / CHECKPOINT_DIR / ckpt.BEST_FILE,
            {
                "counters": self.counters.as_dict(),
                "fingerprint": fingerprint(self.cfg),
                "algorithm": {"modules": self.algorithm.state_dict()},
                "rng": {"torch": torch.get_rng_state()},
                "eval": dict(self.eval_history[-1]),
            },
        )

    def save(self) -> Path:
        self.logger.flush()
        directory = self.run_dir / CHECKPOINT_DIR
        path = ckpt.save_checkpoint(ckpt.checkpoint_path(directory, self.step), self.state())
        ckpt.prune_checkpoints(directory, self.cfg.checkpoint.keep)
        self.saved = (self.step, path)
        return path

    def stop_checkpoint(self) -> str:
        """:meth:`boundary_checkpoint` of a run stopped by a dead collector worker: what a resume continues."""
        return f"checkpoint {self.boundary_checkpoint()} written, continue with resume={self.run_dir}"

    def last_good(self) -> str:
        """Where a run stopped by its env continues: the newest checkpoint, written before the failure."""
        latest = ckpt.latest_checkpoint(self.run_dir / CHECKPOINT_DIR)
        if latest is None:
            return "no checkpoint was written before it"
        return f"the checkpoints before it are intact (resume={self.run_dir} continues from {latest.name})"

    def boundary_checkpoint(self) -> Path:
        """The checkpoint of this batch boundary, written unless the checkpoint hook just wrote it."""
        return self.saved[1] if self.saved is not None and self.saved[0] == self.step else self.save()

    def preempt(self):
        """:meth:`boundary_checkpoint`, as the :class:`~rltorch.training.signals.Preempted` the run stops with."""
        return self.stop.preempted(self.step, self.boundary_checkpoint())

    # -- the end --------------------------------------------------------------------------------
    def finish(self) -> dict:
        """The final evaluation, scalars, surfaces and checkpoint (none after divergence: the summary's
        ``eval`` is then the last evaluation before it, NaN if there was none); the summary."""
        cfg, counters = self.cfg, self.counters
        if self.diverged is not None:
            self.logger.warn(
                f"diverged at env step {self.diverged['env_steps']} (update {self.diverged['updates']}): "
                f"{self.diverged['reason']}; stopping"
            )
        final_checkpoint = None
        if self.diverged is not None:
            if self.last_eval is None:  # a diverged policy is not evaluated (its actions may be NaN)
                self.last_eval = {"return_mean": float("nan"), "return_std": float("nan"), "episodes": 0}
        elif self.last_eval is None or self.last_eval_step != self.step:
            self.evaluate(video=bool(cfg.logger.video), trajectory=True)
        if self.diverged is None:
            for hook in self.hooks["post_steps"]:
                if isinstance(hook, LogScalars | LogSurfaces):  # the final step's, if not logged yet
                    hook.run(self)
            final_checkpoint = str(self.save())
        wall, eval_wall = self.wall_time(), self.eval_time()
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
            "startup_s": None if self.startup_s is None else round(self.startup_s, 3),
            "eval": dict(self.last_eval),
            "eval_history": self.eval_history,
            "diverged": self.diverged is not None,
            "diverged_at": self.diverged,
            "stopped_early": self.stopped,
            "segments": counters.segments,
            "final_checkpoint": final_checkpoint,
            "best": self.best_summary(),
            "run_dir": str(self.run_dir),
        }

    def best_summary(self) -> dict | None:
        """summary.json's ``best`` under ``eval.keep_best``: the evaluation ``best.pt`` holds (read from
        the file, so it is what a later ``load_run(best=True)`` restores), and its path."""
        path = self.run_dir / CHECKPOINT_DIR / ckpt.BEST_FILE
        if not self.cfg.eval.get("keep_best") or not path.is_file():
            return None
        return {**ckpt.load_checkpoint(path)["eval"], "checkpoint": str(path)}
