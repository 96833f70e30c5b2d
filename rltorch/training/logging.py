"""TensorBoard logging with stable tag prefixes (and the same tags to ``logger.tracker``:
:mod:`rltorch.training.trackers`), and the progress bar.

Tags (x axis: env steps):

- ``train/episode_return``, ``train/episode_length``   episodes finished by the collector
- ``eval/return_mean``, ``eval/return_std``           greedy evaluations; ``eval/video`` their episodes
- ``losses/<loss_*>``                                every loss term of the objective
- ``values/td_error``, ``values/q_mean``, ``values/target_mean``
- ``diagnostics/param_norm`` (the early warning of divergence), ``diagnostics/grad_norm``
- ``charts/epsilon``, ``charts/env_steps_per_s``, ``charts/updates_per_s``, ``charts/buffer_size``
- ``params/<name>`` histograms; ``surfaces/value_policy`` images (2-D state envs); ``config`` text
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from rltorch.training.rundir import disk_cause, write_failure

log = logging.getLogger("rltorch.train")


def flatten_config(cfg) -> dict[str, object]:
    """{"algo.lr": 0.001, ...}: a nested config as one level of dotted keys."""
    container = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    flat: dict[str, object] = {}

    def visit(prefix: str, node) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                visit(f"{prefix}.{key}" if prefix else str(key), value)
        else:
            flat[prefix] = node

    visit("", container)
    return flat


def config_markdown(cfg) -> str:
    rows = "\n".join(f"|{key}|{value}|" for key, value in flatten_config(cfg).items())
    return "|key|value|\n|-|-|\n" + rows


def _after_the_newest_event_file(directory: Path) -> None:
    """Waits (under a second) until the clock is past the newest event file's timestamp.

    TensorBoard reads a directory's event files in name order, ``events.out.tfevents.<seconds>.<host>.
    <pid>.<uid>``, and applies a resumed segment's purge step in that order; two segments started in
    the same second of one process sort by the uid as text (".10" before ".9"), which would put the
    resumed segment first and purge the wrong points."""
    stamps = [
        int(p.name.split(".")[3])
        for p in directory.glob("events.out.tfevents.*")
        if p.name.split(".")[3].isdigit()
    ]
    if stamps:
        wait = max(stamps) + 1 - time.time()
        if wait > 0:
            time.sleep(wait)


def _quiet_event_writer_thread(args) -> None:
    """TensorBoard's writer thread re-raises a failed write, which threading prints as a traceback;
    the run reports that error itself, once (:meth:`RunLogger.events`). Other threads' exceptions
    go to the hook that was there before."""
    if type(args.thread).__name__ == "_AsyncWriterThread" and disk_cause(args.exc_value) is not None:
        return
    _quiet_event_writer_thread.previous(args)


def _silence_event_writer_failures() -> None:
    if threading.excepthook is not _quiet_event_writer_thread:
        _quiet_event_writer_thread.previous = threading.excepthook
        threading.excepthook = _quiet_event_writer_thread


class RunLogger:
    """A ``SummaryWriter`` (or nothing, with ``tensorboard=False``), an optional experiment tracker
    (:class:`~rltorch.training.trackers.Tracker`: the same tags at the same steps) and a tqdm bar."""

    def __init__(
        self,
        run_dir: Path,
        *,
        tensorboard: bool,
        progress: bool | None,
        total_steps: int,
        initial_steps: int = 0,
        purge_step: int | None = None,
        tracker=None,
    ):
        self.writer = None
        self.tracker = tracker
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.events_dir = Path(run_dir) / "tensorboard"
            _after_the_newest_event_file(self.events_dir)
            _silence_event_writer_failures()
            with self.events():
                self.writer = SummaryWriter(str(self.events_dir), purge_step=purge_step)
        if progress is None:
            progress = sys.stdout.isatty()
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total_steps,
                initial=initial_steps,
                unit="step",
                file=sys.stdout,
                smoothing=0.1,
                ncols=shutil.get_terminal_size((100, 24)).columns or 100,
            )
        self.quiet = not progress

    @property
    def keeps_media(self) -> bool:
        """Whether an image, video or histogram logged here is kept (by TensorBoard or a tracker):
        with neither (``logger=quiet``), the hooks skip drawing them."""
        return self.writer is not None or self.tracker is not None

    @contextlib.contextmanager
    def events(self):
        """A failed TensorBoard write (a full disk, the file size limit) as one ConfigError naming
        the newest event file; what was written before stays readable."""
        try:
            yield
        except (OSError, RuntimeError) as error:
            cause = disk_cause(error)
            if cause is None:
                raise
            files = sorted(self.events_dir.glob("events.out.tfevents.*"))
            raise write_failure(files[-1] if files else self.events_dir, cause) from None

    def scalars(self, values: dict[str, float], step: int) -> None:
        if self.writer is not None:
            with self.events():
                for tag, value in values.items():
                    self.writer.add_scalar(tag, value, step)
        if self.tracker is not None:
            for tag, value in values.items():
                self.tracker.add("scalar", tag, value, step)

    def histograms(self, module, step: int, prefix: str = "params") -> None:
        for name, parameter in module.named_parameters():
            values = parameter.detach().cpu()
            if self.writer is not None:
                with self.events():
                    self.writer.add_histogram(f"{prefix}/{name}", values, step)
            if self.tracker is not None:
                self.tracker.add("histogram", f"{prefix}/{name}", values.numpy().copy(), step)

    def image(self, tag: str, image: np.ndarray, step: int) -> None:
        if self.writer is not None:
            with self.events():
                self.writer.add_image(tag, image, step, dataformats="HWC")
        if self.tracker is not None:
            self.tracker.add("image", tag, image, step)

    def video(self, tag: str, frames: np.ndarray, step: int, fps: int = 20) -> None:
        """frames [T, 3, H, W] uint8: an animated GIF in TensorBoard's image summary, as ``add_video``
        writes it (encoded by :func:`rltorch.plots.gif_bytes`)."""
        if self.tracker is not None:
            self.tracker.add("video", tag, frames, step, fps=fps)
        if self.writer is not None:
            from tensorboard.compat.proto.summary_pb2 import Summary

            from rltorch.plots import gif_bytes

            _, channels, height, width = frames.shape
            image = Summary.Image(
                height=height, width=width, colorspace=channels, encoded_image_string=gif_bytes(frames, fps)
            )
            with self.events():
                self.writer.file_writer.add_summary(
                    Summary(value=[Summary.Value(tag=tag, image=image)]), step
                )

    def text(self, tag: str, text: str, step: int = 0) -> None:
        if self.writer is not None:
            with self.events():
                self.writer.add_text(tag, text, step)

    def advance(self, steps: int, **postfix) -> None:
        if self.bar is not None:
            self.bar.update(steps)
            if postfix:
                self.bar.set_postfix(postfix, refresh=False)

    def note(self, message: str) -> None:
        """An event worth a line (evaluations): above the bar on a terminal, to the log otherwise."""
        if self.bar is not None:
            self.bar.write(message)
        else:
            log.info(message)

    def warn(self, message: str) -> None:
        if self.bar is not None:
            self.bar.write(message)
        else:
            log.error(message)

    def flush(self) -> None:
        """Events written so far reach the disk and the tracker (before a checkpoint: a kill then
        loses nothing it covers)."""
        if self.writer is not None:
            with self.events():
                self.writer.flush()
        if self.tracker is not None:
            self.tracker.commit()

    def close(self) -> None:
        """The end of a finished run (a killed one never gets here: its tracker run stays open to resume)."""
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            with self.events():
                self.writer.flush()
                self.writer.close()
        if self.tracker is not None:
            self.tracker.close(finished=True)
