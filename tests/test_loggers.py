"""Experiment trackers beside TensorBoard (logger=csv | mlflow | wandb) and the Optuna sweeper.

Each tracker is read back with its own client and compared with the TensorBoard events of the same
run: the same tags, steps and values. A run killed between a tracker commit and its checkpoint
resumes into the same tracker run with neither lost nor repeated points.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import script_server
import yaml

from rltorch.errors import ConfigError
from rltorch.training import compose_config, train

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["experiment=smoke", "logger.progress=false", "logger.video=false"]


@pytest.fixture(scope="module")
def _migrated_store(tmp_path_factory) -> Path:
    """An empty MLflow SQLite store with its schema migrated (MLflow's migrations take 1.5-2.5 s)."""
    from mlflow import MlflowClient

    path = tmp_path_factory.mktemp("mlflow") / "empty.db"
    MlflowClient(tracking_uri=f"sqlite:///{path}").search_experiments()
    return path


@pytest.fixture
def mlflow_uri(tmp_path, _migrated_store) -> str:
    """A tracking URI of this test's own SQLite store: a copy of the migrated empty one."""
    path = tmp_path / "mlflow.db"
    shutil.copyfile(_migrated_store, path)
    return f"sqlite:///{path}"


def tensorboard_scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def mlflow_scalars(uri: str, run_id: str) -> dict[str, list[tuple[int, float]]]:
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    keys = client.get_run(run_id).data.metrics
    return {
        key: [(m.step, m.value) for m in sorted(client.get_metric_history(run_id, key), key=_order)]
        for key in keys
    }


def _order(metric):
    return (metric.step, metric.timestamp)


def assert_same_points(tracker: dict, board: dict, *, skip=lambda tag: False) -> None:
    """Every TensorBoard tag is in the tracker with the same steps and (float32) values."""
    tags = {tag for tag in board if not skip(tag)}
    assert tags <= set(tracker), sorted(tags - set(tracker))
    for tag in tags:
        steps = [step for step, _ in tracker[tag]]
        assert steps == [step for step, _ in board[tag]], tag
        for (_, ours), (_, theirs) in zip(tracker[tag], board[tag], strict=True):
            assert ours == pytest.approx(theirs, rel=1e-6, abs=1e-6), tag


@pytest.mark.slow
def test_mlflow_holds_every_tensorboard_point_and_the_config(tmp_path, mlflow_uri):
    uri = mlflow_uri
    cfg = compose_config([*SMALL, "logger=mlflow", f"logger.mlflow_tracking_uri={uri}"])
    train(cfg, tmp_path / "run")
    run_id = json.loads((tmp_path / "run" / "tracker.json").read_text())["run_id"]
    board = tensorboard_scalars(tmp_path / "run")
    assert {"train/episode_return", "eval/return_mean", "losses/loss_q", "values/td_error"} <= set(board)
    assert_same_points(mlflow_scalars(uri, run_id), board)

    from mlflow import MlflowClient

    run = MlflowClient(tracking_uri=uri).get_run(run_id)
    assert run.info.status == "FINISHED"
    assert run.data.params["algo.name"] == "approx_q" and float(run.data.params["algo.lr"]) == cfg.algo.lr
    assert run.data.params["train.total_steps"] == "2048"
    assert run.data.tags["rltorch.run_dir"] == str((tmp_path / "run").absolute())


@pytest.mark.slow
def test_a_kill_between_the_mlflow_commit_and_the_checkpoint_resumes_without_a_repeated_point(
    tmp_path, monkeypatch, mlflow_uri
):
    """The second checkpoint write fails after its commit (the worst moment to die): the resumed
    segment continues the same MLflow run, which then equals an uninterrupted run's, point for point."""
    from rltorch.training import checkpoint as ckpt

    uri = mlflow_uri
    overrides = [
        *SMALL,
        "logger=mlflow",
        f"logger.mlflow_tracking_uri={uri}",
        "checkpoint.every=256",
        "logger.scalars_every=256",
        "train.total_steps=1024",
    ]
    train(compose_config(overrides), tmp_path / "whole")

    save, calls = ckpt.save_checkpoint, []

    def dies_on_the_second(path, state):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return save(path, state)

    monkeypatch.setattr(ckpt, "save_checkpoint", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        train(compose_config(overrides), tmp_path / "killed")
    monkeypatch.setattr(ckpt, "save_checkpoint", save)
    state = json.loads((tmp_path / "killed" / "tracker.json").read_text())
    assert state["committed_step"] > 256  # committed past the only checkpoint written
    train(compose_config(overrides), tmp_path / "killed", resume=True)
    assert json.loads((tmp_path / "killed" / "tracker.json").read_text())["run_id"] == state["run_id"]

    def timing(tag):
        return tag.endswith("_per_s")

    whole = json.loads((tmp_path / "whole" / "tracker.json").read_text())["run_id"]
    resumed = mlflow_scalars(uri, state["run_id"])
    reference = mlflow_scalars(uri, whole)
    assert set(resumed) == set(reference)
    for tag in reference:
        if not timing(tag):
            assert resumed[tag] == reference[tag], tag
        else:
            assert [s for s, _ in resumed[tag]] == [s for s, _ in reference[tag]], tag
    assert_same_points(resumed, tensorboard_scalars(tmp_path / "killed"), skip=timing)


@pytest.mark.slow
def test_csv_tracker_writes_every_scalar_as_step_value_rows(tmp_path):
    train(compose_config([*SMALL, "logger=csv"]), tmp_path / "run")
    scalars = tmp_path / "run" / "csv" / "scalars"
    rows = {
        str(path.relative_to(scalars).with_suffix("")): [
            (int(step), float(value))
            for step, value in (line.split(",") for line in path.read_text().split())
        ]
        for path in scalars.rglob("*.csv")
    }
    assert_same_points(rows, tensorboard_scalars(tmp_path / "run"))


def wandb_records(path: Path) -> list:
    """The protobuf records of an offline W&B run file, read independently of wandb's own reader
    (W&B's record log: a 7-byte header, 32 KiB blocks of records with a 7-byte CRC / length /
    type header each, a record split over blocks as FIRST / MIDDLE / LAST pieces)."""
    import struct

    from wandb.proto import wandb_internal_pb2

    data, block, position, pieces, records = path.read_bytes(), 32768, 7, b"", []
    assert data[:4] == b":W&B"
    while position + 7 <= len(data):
        if block - position % block < 7:
            position += block - position % block
            continue
        _, length, kind = struct.unpack("<IHB", data[position : position + 7])
        position += 7
        pieces += data[position : position + length]
        position += length
        if kind in (1, 4):  # FULL, LAST
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pieces)
            records.append(record)
            pieces = b""
    return records


@pytest.mark.slow
def test_wandb_offline_run_holds_every_tensorboard_point_and_the_config(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "config"))
    train(compose_config([*SMALL, "logger=wandb"]), tmp_path / "run")
    (run_file,) = (tmp_path / "run" / "wandb").glob("offline-run-*/run-*.wandb")
    records = wandb_records(run_file)
    scalars: dict[str, list[tuple[int, float]]] = {}
    images = set()
    for record in records:
        if record.WhichOneof("record_type") != "history":
            continue
        items = record.history.item
        row = {item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in items}
        images |= {item.nested_key[0] for item in items if list(item.nested_key[1:]) == ["_type"]}
        for key, value in row.items():
            step_key = key.rpartition("/")[0] + "/step"
            if not key.startswith("_") and not key.endswith("/step") and step_key in row:
                scalars.setdefault(key, []).append((row[step_key], value))
    assert_same_points(scalars, tensorboard_scalars(tmp_path / "run"))
    assert {"surfaces/value_policy", "eval/trajectory"} <= images
    (config,) = [r.config for r in records if r.WhichOneof("record_type") == "config"]
    values = {item.key: json.loads(item.value_json) for item in config.update}
    assert values["algo.name"] == "approx_q" and values["train.total_steps"] == 2048
    assert json.loads((tmp_path / "run" / "tracker.json").read_text())["run_id"] in run_file.name


def test_a_missing_tracker_package_names_the_extra(monkeypatch):
    import importlib.util

    from rltorch.training.trackers import check_tracker

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "mlflow" else real(name))
    with pytest.raises(ConfigError, match=r"logger.tracker=mlflow needs the mlflow package: .*\.\[mlflow\]"):
        check_tracker(compose_config(["logger=mlflow"]).logger)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["logger.tracker=neptune"], r"logger.tracker='neptune' is not one of \['none', 'csv'"),
        (["logger.wandb_mode=cloud"], r"logger.wandb_mode='cloud' is not one of \['offline', 'online'\]"),
        (["objective=eval.return"], r"objective='eval.return' is not one of \['judged.return_mean'"),
        (["objective=judged.return_mean"], r"objective=judged.return_mean needs judge.episodes >= 1"),
        (["judge.episodes=4", "judge.seed=12345"], r"judge.seed \(12345\) is eval.seed"),
        (["judge.episodes=4", "judge.best=true"], r"judge.best=true .* needs eval.keep_best=true"),
        (["judge.episodes=-1"], r"judge.episodes must be >= 0, got -1"),
    ],
)
def test_bad_tracker_judge_and_objective_settings_are_one_clear_error(tmp_path, overrides, message):
    with pytest.raises(ConfigError, match=message):
        train(compose_config(["experiment=smoke", *overrides]), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_the_judged_policy_and_the_objective_are_what_rltorch_judge_reports(tmp_path):
    from rltorch.training.app import objective_value
    from rltorch.training.judge import judge_run

    summary = train(compose_config([*SMALL, "judge.episodes=6"]), tmp_path / "run")
    again = judge_run(tmp_path / "run", episodes=6)
    assert summary["judged"]["policy"] == "final" and summary["judged"]["seed"] == 50_000
    assert summary["judged"]["return_mean"] == pytest.approx(again["return_mean"], rel=1e-6)
    assert objective_value(summary, "judged.return_mean") == pytest.approx(again["return_mean"], rel=1e-6)
    assert objective_value(summary, "eval.return_mean") == summary["eval"]["return_mean"]
    with pytest.raises(ConfigError, match="no judged.success_rate"):
        objective_value(summary, "judged.success_rate")
    board = tensorboard_scalars(tmp_path / "run")
    assert board["judged/return_mean"] == [(2048, pytest.approx(again["return_mean"], rel=1e-6))]


@pytest.mark.slow
@pytest.mark.subprocess
def test_optuna_sweeper_runs_trials_and_reports_the_best_judged_return(tmp_path):
    command = [
        "-m",
        "experiment=tune_pendulum_actor_critic",
        "hydra.sweeper.n_trials=3",
        "hydra/launcher=basic",
        "train.total_steps=4096",
        "env.num_envs=256",
        "algo.frames_per_batch=256",
        "eval.every=2048",
        "eval.episodes=4",
        "judge.episodes=4",
        "logger.tensorboard=false",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    result = script_server.run(ROOT / "scripts" / "train.py", *command, cwd=tmp_path, env=env, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    best = yaml.safe_load((tmp_path / "sweep" / "optimization_results.yaml").read_text())
    trials = [json.loads(p.read_text()) for p in sorted((tmp_path / "sweep").glob("*/summary.json"))]
    assert len(trials) == 3
    values = [trial["judged"]["return_mean"] for trial in trials]
    assert best["best_value"] == pytest.approx(max(values), rel=1e-6)
    winner = trials[values.index(max(values))]
    saved = yaml.safe_load((Path(winner["run_dir"]) / "config.yaml").read_text())
    assert best["best_params"]["algo.actor_lr"] == pytest.approx(saved["algo"]["actor_lr"])
    assert len({trial["run_dir"] for trial in trials}) == 3
    assert all(
        0.01 <= yaml.safe_load((Path(t["run_dir"]) / "config.yaml").read_text())["algo"]["critic_lr"] <= 0.5
        for t in trials
    )


def test_the_evaluation_video_is_a_gif_of_every_frame_at_its_rate(tmp_path):
    """RunLogger.video writes TensorBoard's image summary of an animated GIF (what add_video writes):
    read back, it has every frame at 1000 / fps ms, and a pendulum clip (four colours) decodes to
    exactly the frames drawn."""
    import io

    import numpy as np
    from PIL import Image, ImageSequence
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rltorch.plots import pendulum_frames
    from rltorch.training.logging import RunLogger

    frames = pendulum_frames(np.linspace(0.0, 6.0, 120))
    logger = RunLogger(tmp_path / "run", tensorboard=True, progress=False, total_steps=10)
    logger.video("eval/video", frames, 7, fps=25)
    logger.close()
    events = EventAccumulator(str(tmp_path / "run" / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    (image,) = events.Images("eval/video")
    assert (image.step, image.width, image.height) == (7, 64, 64)
    gif = Image.open(io.BytesIO(image.encoded_image_string))
    decoded = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(gif)]
    assert len(decoded) == 120 and gif.info["duration"] == 40
    assert np.array_equal(np.stack(decoded), frames.transpose(0, 2, 3, 1))
