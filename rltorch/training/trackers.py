"""Experiment trackers beside TensorBoard: ``logger.tracker=csv | mlflow | wandb``.

Each receives what the run writes to TensorBoard under the same tags and steps (scalars; images,
videos and histograms where the backend stores them) and the flattened config as parameters.
The runs are TorchRL loggers (``CSVLogger``, ``MLFlowLogger``, ``WandbLogger``); MLflow scalars go
through ``MlflowClient.log_batch`` (one store transaction per commit instead of one per point) and
images through the backends' own clients, which TorchRL's loggers lack.

Exact resume: points are held in memory until :meth:`Tracker.commit`, which the run calls right
before each checkpoint and at its end. ``<run_dir>/tracker.json`` records the tracker's run id and
the last committed step, so a resumed segment continues the same MLflow / W&B run and drops the
points at or before that step (a resumed run recomputes them, identically): no point is lost or
logged twice, as TensorBoard's ``purge_step`` does for the event files.

What each backend keeps:

| backend | scalars | images | videos | histograms | where |
|---|---|---|---|---|---|
| csv | yes | no | .pt | no | ``<run_dir>/csv/scalars/<tag>.csv`` |
| mlflow | yes | yes | no (*) | no | ``logger.mlflow_tracking_uri`` (MLflow's store) |
| wandb | yes | yes | yes | yes | ``<run_dir>/wandb`` (offline) or the server |

(*) TorchRL's MLflow video needs torchcodec, which the CPU install does not carry.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from rltorch.choices import TRACKERS
from rltorch.errors import ConfigError
from rltorch.training.rundir import write_json_atomic

log = logging.getLogger("rltorch.train")

TRACKER_FILE = "tracker.json"
EXTRAS = {"mlflow": ("mlflow", "mlflow"), "wandb": ("wandb", "wandb")}  # tracker -> (module, extra)
KEEPS = {  # what each backend stores; the rest is not held for it
    "csv": ("scalar", "video"),
    "mlflow": ("scalar", "image"),
    "wandb": ("scalar", "image", "video", "histogram"),
}
MLFLOW_BATCH = 1000  # MLflow's limit of metrics per log_batch call


def check_tracker(logger_cfg) -> None:
    """One ConfigError naming the extra to install when the tracker's package is missing."""
    tracker = str(logger_cfg.get("tracker", "none"))
    if tracker in EXTRAS:
        module, extra = EXTRAS[tracker]
        if importlib.util.find_spec(module) is None:
            raise ConfigError(
                f"logger.tracker={tracker} needs the {module} package: "
                f"pip install -c constraints.txt -e .[{extra}]"
            )


def _experiment_name(cfg) -> str:
    return str(cfg.logger.tracker_project)


def _run_name(cfg, run_dir: Path) -> str:
    return f"{cfg.experiment}-seed{cfg.seed}-{run_dir.name}"


class Tracker:
    """One tracker run (TorchRL logger) fed from :class:`~rltorch.training.logging.RunLogger`."""

    def __init__(self, cfg, run_dir: Path, *, resume: bool, flat_config: dict):
        self.kind = str(cfg.logger.tracker)
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / TRACKER_FILE
        saved = json.loads(self.path.read_text()) if resume and self.path.is_file() else {}
        if saved and saved.get("tracker") != self.kind:
            raise ConfigError(
                f"logger.tracker={self.kind}: {self.path} was written by tracker {saved.get('tracker')!r}"
            )
        self.committed_step = int(saved.get("committed_step", -1))
        self.pending: list[tuple] = []
        self.warned: set[str] = set()
        self.last_timestamp = (
            0  # MLflow orders a step's points by timestamp: one millisecond apart, in logged order
        )
        self.logger = self._open(cfg, saved.get("run_id"))
        self.run_id = self._live_run_id()
        self._write_state()
        if not saved:
            self.logger.log_hparams({key: _param(value) for key, value in flat_config.items()})

    # -- the backends ---------------------------------------------------------------------------
    def _open(self, cfg, run_id: str | None):
        name = _run_name(cfg, self.run_dir)
        if self.kind == "csv":
            from torchrl.record.loggers.csv import CSVLogger

            return CSVLogger(exp_name="csv", log_dir=str(self.run_dir))
        if self.kind == "mlflow":
            import mlflow

            if cfg.logger.mlflow_tracking_uri:
                mlflow.set_tracking_uri(str(cfg.logger.mlflow_tracking_uri))
            return _ResumableMLflowLogger(
                _experiment_name(cfg),
                tracking_uri=mlflow.get_tracking_uri(),
                run_id=run_id,
                run_name=name,
                tags={"rltorch.run_dir": str(self.run_dir), "rltorch.experiment": str(cfg.experiment)},
            )
        if self.kind == "wandb":
            from torchrl.record.loggers.wandb import WandbLogger

            os.environ.setdefault("WANDB_SILENT", "true")
            mode = str(cfg.logger.wandb_mode)
            return WandbLogger(
                exp_name=name,
                offline=mode == "offline",
                save_dir=str(self.run_dir),
                id=run_id,
                project=_experiment_name(cfg),
                mode=mode,
                log_env_packages=False,
            )
        raise ConfigError(f"logger.tracker={self.kind!r} is not one of {list(TRACKERS)}")

    def _live_run_id(self) -> str | None:
        if self.kind == "mlflow":
            return self.logger.experiment.info.run_id
        if self.kind == "wandb":
            return self.logger.experiment.id
        return None

    def _write_state(self) -> None:
        write_json_atomic(
            self.path, {"tracker": self.kind, "run_id": self.run_id, "committed_step": self.committed_step}
        )

    # -- what the run logs ----------------------------------------------------------------------
    def add(self, kind: str, tag: str, value, step: int, **extra) -> None:
        if kind in KEEPS[self.kind] and step > self.committed_step:
            self.pending.append((kind, tag, value, int(step), extra))

    def commit(self) -> None:
        """Everything held reaches the backend, then ``tracker.json`` records the step reached."""
        if not self.pending:
            return
        scalars = [item for item in self.pending if item[0] == "scalar"]
        if scalars:
            self._scalars(scalars)
        for kind, tag, value, step, extra in self.pending:
            if kind != "scalar":
                self._media(kind, tag, value, step, **extra)
        self.committed_step = max(self.committed_step, max(item[3] for item in self.pending))
        self.pending = []
        self._write_state()

    def _scalars(self, items: list[tuple]) -> None:
        if self.kind == "mlflow":
            from mlflow import MlflowClient
            from mlflow.entities import Metric

            start = max(int(time.time() * 1000), self.last_timestamp + 1)
            metrics = [
                Metric(tag, float(value), start + i, step) for i, (_, tag, value, step, _) in enumerate(items)
            ]
            self.last_timestamp = start + len(items)
            client = MlflowClient()
            for start in range(0, len(metrics), MLFLOW_BATCH):
                client.log_batch(self.run_id, metrics=metrics[start : start + MLFLOW_BATCH], synchronous=True)
            return
        for _, tag, value, step, _ in items:
            self.logger.log_scalar(tag, float(value), step=step)

    def _media(self, kind: str, tag: str, value, step: int, **extra) -> None:
        try:
            if kind == "image":
                self._image(tag, value, step)
            elif kind == "video":
                self._video(tag, value, step, **extra)
            elif kind == "histogram":
                self.logger.log_histogram(tag, value, step=step, bins=64)
        except Exception as error:  # a media format a backend refuses must not stop a run
            if (kind, self.kind) not in self.warned:
                self.warned.add((kind, self.kind))
                log.warning("logger.tracker=%s: %s %s not logged: %s", self.kind, kind, tag, error)

    def _image(self, tag: str, image: np.ndarray, step: int) -> None:
        if self.kind == "mlflow":
            from mlflow import MlflowClient

            MlflowClient().log_image(self.run_id, image, key=tag.replace("/", "_"), step=step)
        elif self.kind == "wandb":
            import wandb

            from rltorch.compat import wandb_log_payload

            wandb_log_payload(self.logger, {tag: wandb.Image(image)}, step)

    def _video(self, tag: str, frames: np.ndarray, step: int, fps: int = 20) -> None:
        import torch

        self.logger.log_video(tag, torch.as_tensor(frames), step=step, fps=fps)

    def close(self, *, finished: bool) -> None:
        """Commits what is held; a finished run also ends the tracker run (MLflow FINISHED, W&B finish)."""
        self.commit()
        if not finished:
            return
        if self.kind == "mlflow":
            import mlflow

            mlflow.end_run("FINISHED")
        elif self.kind == "wandb":
            self.logger.experiment.finish()
        elif self.kind == "csv":
            for handle in self.logger.experiment.files.values():
                handle.close()

    def abandon(self) -> None:
        """A run stopped by an exception in this process: the tracker run is left resumable (MLflow
        KILLED, W&B finished with exit code 1) and what was not committed is dropped, as a kill would."""
        self.pending = []
        try:
            if self.kind == "mlflow":
                import mlflow

                mlflow.end_run("KILLED")
            elif self.kind == "wandb":
                self.logger.experiment.finish(exit_code=1)
        except Exception as error:  # the run's own exception is the one to report
            log.warning("logger.tracker=%s: the tracker run was not closed: %s", self.kind, error)


def _param(value):
    """A config value as a parameter the trackers accept (lists and None as text)."""
    return value if isinstance(value, (bool, int, float, str)) else str(value)


def _resumable_mlflow_logger():
    from torchrl.record.loggers.mlflow import MLFlowLogger

    class ResumableMLflowLogger(MLFlowLogger):
        """TorchRL's MLflow logger that continues a run by id (a resumed segment) and names new runs."""

        def __init__(self, exp_name: str, tracking_uri: str, *, run_id=None, run_name=None, tags=None):
            self._resume_run_id, self._run_name, self._run_tags = run_id, run_name, tags
            super().__init__(exp_name, tracking_uri)

        def _create_experiment(self):
            import mlflow

            if self._resume_run_id:
                run = mlflow.start_run(run_id=self._resume_run_id)
                self.id = run.info.experiment_id
                return run
            experiment = mlflow.get_experiment_by_name(self._mlflow_kwargs["name"])
            self.id = (
                experiment.experiment_id
                if experiment is not None
                else mlflow.create_experiment(self._mlflow_kwargs["name"])
            )
            return mlflow.start_run(experiment_id=self.id, run_name=self._run_name, tags=self._run_tags)

        def log_hparams(self, cfg: dict) -> None:
            from mlflow import MlflowClient
            from mlflow.entities import Param

            params = [Param(key, str(value)[:6000]) for key, value in cfg.items()]
            client = MlflowClient()
            for start in range(0, len(params), 100):
                client.log_batch(self.experiment.info.run_id, params=params[start : start + 100])

    return ResumableMLflowLogger


def _ResumableMLflowLogger(*args, **kwargs):  # noqa: N802 (a class, built when mlflow is used)
    return _resumable_mlflow_logger()(*args, **kwargs)
