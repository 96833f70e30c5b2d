"""Periodic work of a run, one hook each: scalars, histograms, surfaces, evaluation, keep-best,
stop rules, the progress bar, the time limit and checkpoints.

The hook points mirror TorchRL's ``Trainer`` (``torchrl/trainers/trainers.py``): after each batch's
updates the trainer calls ``post_steps`` (logs and evaluation), then ``post_steps_log`` (progress,
time limit), then, unless the run stops, ``save`` (checkpoints); ``post_eval`` runs after every
evaluation. A hook is due when a multiple of its period (``every``, in the run's step unit) lies in
(previous, step]. Adding a periodic action is one :class:`Hook` and one line in :func:`default_hooks`.
"""

from __future__ import annotations

import math
import time

from rltorch.algorithms.networks import parameter_norm
from rltorch.errors import ConfigError
from rltorch.training.evaluation import EvalResult, eval_options, evaluate
from rltorch.training.media import rendered_episode, surface_figure, trajectory_image
from rltorch.training.state import best_eval

POINTS = ("post_steps", "post_steps_log", "save", "post_eval")


def due(step: int, previous: int, every: int) -> bool:
    """True when a multiple of ``every`` lies in (previous, step]."""
    return every > 0 and step // every > previous // every


class Hook:
    """A periodic action: ``run(trainer)`` whenever a multiple of ``every`` is crossed."""

    point = "post_steps"

    def __init__(self, every: int = 0):
        self.every = int(every)

    def start(self, trainer) -> None:
        """Called once before the first batch (a resumed run: at its checkpoint's step)."""

    def __call__(self, trainer, step: int, previous: int) -> None:
        if due(step, previous, self.every):
            self.run(trainer)

    def run(self, trainer) -> None:
        raise NotImplementedError


class LogScalars(Hook):
    """``charts/``, ``diagnostics/``, ``losses/`` and ``values/``: the algorithm's scalars, rates,
    parameter norms and the update window's means; at most once per step."""

    def start(self, trainer) -> None:
        self.last_step = trainer.step if trainer.step else -1  # logged before that step's checkpoint
        self.clock = (time.perf_counter(), trainer.counters.env_steps, trainer.counters.updates)

    def run(self, trainer) -> None:
        step, counters, algorithm = trainer.step, trainer.counters, trainer.algorithm
        if step == self.last_step:
            return
        self.last_step = step
        now, steps0, updates0 = self.clock
        elapsed = max(time.perf_counter() - now, 1e-9)
        values = {
            **algorithm.scalars(),
            "charts/env_steps_per_s": (counters.env_steps - steps0) / elapsed,
            "charts/updates_per_s": (counters.updates - updates0) / elapsed,
        }
        networks = algorithm.networks()
        values["diagnostics/param_norm"] = math.sqrt(sum(parameter_norm(m) ** 2 for m in networks.values()))
        if len(networks) > 1:
            for name, module in networks.items():
                values[f"diagnostics/param_norm_{name}"] = parameter_norm(module)
        values.update(trainer.window.means())
        trainer.logger.scalars(values, step)
        self.clock = (time.perf_counter(), counters.env_steps, counters.updates)


class LogHistograms(Hook):
    def run(self, trainer) -> None:
        if not trainer.logger.keeps_media:
            return
        for name, module in trainer.algorithm.networks().items():
            trainer.logger.histograms(module, trainer.step, prefix=f"params/{name}")


class LogSurfaces(Hook):
    """``surfaces/value_policy``: V (or max_u Q) and the policy over a 2-D state box (slide 55);
    its time counts as evaluation time."""

    def start(self, trainer) -> None:
        self.last_step = trainer.step if trainer.step else -1

    def __call__(self, trainer, step: int, previous: int) -> None:
        if due(step, previous, self.every):
            start = time.perf_counter()
            self.run(trainer)
            trainer.segment_eval_time += time.perf_counter() - start

    def run(self, trainer) -> None:
        if trainer.step == self.last_step or not trainer.logger.keeps_media:
            return
        self.last_step = trainer.step
        parts = trainer.parts
        title = f"{parts.info.name}, {trainer.algorithm.step_name} {trainer.step}"
        figure = surface_figure(parts, title=title, device=trainer.cfg.train.device)
        if figure is not None:
            from rltorch.plots import figure_to_array

            trainer.logger.image("surfaces/value_policy", figure_to_array(figure), trainer.step)


class Evaluate(Hook):
    """Greedy episodes of ``eval_policy`` on the evaluation env (``eval/``); ``video`` and
    ``trajectory`` (also on with video) log the first episode's media, where the logger keeps
    media. Not at the run's last step: the final evaluation follows it."""

    def __init__(self, every: int, *, video: bool, video_every: int):
        super().__init__(every)
        self.video, self.video_every = bool(video), int(video_every)
        self.render_failed = False

    def start(self, trainer) -> None:
        rule = trainer.cfg.eval.get("success", "last")
        if rule != "last" and not trainer.parts.info.has_success:
            raise ConfigError(
                f"eval.success={rule} needs an env with a success signal; {trainer.parts.info.name!r} has none"
            )

    def __call__(self, trainer, step: int, previous: int) -> None:
        if step < trainer.budget and not trainer.algorithm.finished and due(step, previous, self.every):
            video = self.video and due(step, previous, self.video_every)
            trainer.new_eval = self.run(trainer, video=video)

    def run(self, trainer, *, video: bool = False, trajectory: bool = False) -> EvalResult:
        start = time.perf_counter()
        parts, step, logger = trainer.parts, trainer.step, trainer.logger
        info = parts.info
        video, trajectory = video and logger.keeps_media, trajectory and logger.keeps_media
        result = evaluate(
            parts.eval_env,
            trainer.algorithm.eval_policy,
            seed=trainer.cfg.eval.seed,
            keep_observations=(video or trajectory) and info.state is not None,
            **eval_options(trainer.cfg.eval, info),
        )
        values = {
            "eval/return_mean": result.return_mean,
            "eval/return_std": result.return_std,
            "eval/episode_length": float(result.lengths.float().mean()),
        }
        if result.success_rate is not None:
            values["eval/success_rate"] = result.success_rate
        logger.scalars(values, step)
        if result.observations is not None:
            length = int(result.lengths[0])
            states = info.state.from_observation(result.observations[0, :length].cpu())
            if video and info.state.render is not None:
                logger.video("eval/video", info.state.render(states), step)
            title = f"{info.name}: evaluation episode 1, {trainer.algorithm.step_name} {step}"
            logger.image("eval/trajectory", trajectory_image(info, result, states, length, title), step)
        elif video and info.can_render and not self.render_failed:
            try:
                logger.video("eval/video", rendered_episode(trainer.cfg, parts), step, fps=25)
            except Exception as error:  # no OpenGL context here: say so once, keep training
                self.render_failed = True
                logger.warn(
                    f"eval/video: rendering is not available here ({type(error).__name__}: {error}); no videos"
                )
        trainer.segment_eval_time += time.perf_counter() - start
        trainer.last_eval, trainer.last_eval_step = result.as_dict(), step
        trainer.eval_history.append(
            {
                "env_steps": trainer.counters.env_steps,
                "updates": trainer.counters.updates,
                "wall_time_s": round(trainer.wall_time(), 3),
                "train_wall_time_s": round(trainer.wall_time() - trainer.eval_time(), 3),
                **result.as_dict(),
            }
        )
        trainer.call("post_eval")
        success = "" if result.success_rate is None else f"  success {result.success_rate:5.2f}"
        logger.note(
            f"step {step:>8d}  eval return {result.return_mean:9.2f} +- {result.return_std:7.2f}{success}  "
            f"({result.episodes} episodes, {trainer.wall_time():6.1f} s)"
        )
        return result


class KeepBest(Hook):
    """``eval.keep_best``: ``checkpoints/best.pt`` after every evaluation that is the best so far."""

    point = "post_eval"

    def __call__(self, trainer, step: int, previous: int) -> None:
        if best_eval(trainer.eval_history) is trainer.eval_history[-1]:
            trainer.save_best()


class StopRules(Hook):
    """``train.stop_return`` / ``train.stop_success_rate``: stop once an evaluation reaches them."""

    def __init__(self, stop_return, stop_success):
        super().__init__()
        self.stop_return, self.stop_success = stop_return, stop_success

    def start(self, trainer) -> None:
        if self.stop_success is not None and not trainer.parts.info.has_success:
            raise ConfigError(
                f"train.stop_success_rate needs an env with a success signal; {trainer.parts.info.name!r} has none"
            )

    def __call__(self, trainer, step: int, previous: int) -> None:
        result = trainer.new_eval
        if result is None:
            return
        if self.stop_return is not None and result.return_mean >= float(self.stop_return):
            trainer.stopped = True
        if self.stop_success is not None and result.success_rate >= float(self.stop_success):
            trainer.stopped = True


class Progress(Hook):
    """The progress bar: the steps done, what the algorithm shows (epsilon, sigma, a planner's
    change) and the newest evaluation's return."""

    point = "post_steps_log"

    def __call__(self, trainer, step: int, previous: int) -> None:
        if trainer.logger.bar is None:
            return
        postfix = trainer.algorithm.progress()
        if trainer.last_eval is not None:
            postfix["eval"] = f"{trainer.last_eval['return_mean']:.1f}"
        trainer.logger.advance(step - previous, **postfix)


class TimeLimit(Hook):
    """``train.time_limit_s``: stop once the run's wall time (all segments) reaches it; with
    ``training_only`` (``train.train_time_limit_s``) its training time, the wall time less the
    evaluations' (what ``train_wall_time_s`` reports)."""

    point = "post_steps_log"

    def __init__(self, limit_s: float, training_only: bool = False):
        super().__init__()
        self.limit_s = float(limit_s)
        self.training_only = training_only
        self.key = "train.train_time_limit_s" if training_only else "train.time_limit_s"

    def __call__(self, trainer, step: int, previous: int) -> None:
        spent = trainer.wall_time() - (trainer.eval_time() if self.training_only else 0.0)
        if spent >= self.limit_s:
            trainer.logger.note(f"time limit {self.key}={self.limit_s:g} reached at env step {step}")
            trainer.stopped = True


class Checkpoint(Hook):
    point = "save"

    def run(self, trainer) -> None:
        trainer.save()


def default_hooks(cfg) -> list[Hook]:
    """The hooks of a run, in calling order within each point, with their periods from config."""
    hooks: list[Hook] = [
        LogScalars(cfg.logger.scalars_every),
        LogHistograms(cfg.logger.histograms_every),
        LogSurfaces(cfg.logger.surfaces_every),
        Evaluate(cfg.eval.every, video=cfg.logger.video, video_every=cfg.logger.video_every),
        StopRules(cfg.train.stop_return, cfg.train.get("stop_success_rate")),
        Progress(),
    ]
    if cfg.train.get("time_limit_s") is not None:
        hooks.append(TimeLimit(cfg.train.time_limit_s))
    if cfg.train.get("train_time_limit_s") is not None:
        hooks.append(TimeLimit(cfg.train.train_time_limit_s, training_only=True))
    if cfg.eval.get("keep_best"):
        hooks.append(KeepBest())
    hooks.append(Checkpoint(cfg.checkpoint.every))
    return hooks
