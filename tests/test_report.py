"""scripts/report.py on tiny runs: grouping by config without the seed, the IQM against scipy's
trimmed mean, bootstrap intervals around the mean curve, the figure and the Markdown table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import script_server
from scipy.stats import trim_mean

from rltorch.errors import ConfigError
from rltorch.report import find_runs, group_curve, group_runs, load_run_record, report
from rltorch.training import compose_config, train

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "experiment=smoke",
    "train.total_steps=512",
    "eval.every=128",
    "eval.episodes=2",
    "checkpoint.every=0",
]
TINY += [
    "logger.progress=false",
    "logger.video=false",
    "logger.histograms_every=0",
    "logger.surfaces_every=0",
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    # the first run in a process pays one-time lazy imports inside its training time, which can
    # push its first evaluation past the others' last on the train-seconds axis: warm up first
    train(compose_config(TINY), tmp_path_factory.mktemp("warm_up"))
    summaries = {}
    for name, overrides in {
        "a0": ["seed=0"],
        "a1": ["seed=1"],
        "a2": ["seed=2"],
        "b0": ["seed=0", "algo.lr=0.01"],
    }.items():
        summaries[name] = train(compose_config([*TINY, *overrides]), root / name)
    return root, summaries


@pytest.mark.slow
def test_groups_by_config_without_the_seed(runs):
    root, _ = runs
    records = [load_run_record(path, ("eval/return_mean",)) for path in find_runs([root])]
    groups = group_runs(records)
    assert sorted(groups) == ["algo.lr=0.002", "algo.lr=0.01"]
    assert [r.seed for r in groups["algo.lr=0.002"]] == [0, 1, 2]


@pytest.mark.slow
def test_iqm_and_curves(runs, tmp_path):
    root, summaries = runs
    text = report([root], tmp_path / "out", ("eval/return_mean",), reps=300)
    finals = np.array([summaries[name]["eval"]["return_mean"] for name in ("a0", "a1", "a2")])
    row = next(line for line in text.splitlines() if line.startswith("| algo.lr=0.002"))
    assert f"{trim_mean(finals, 0.25):.3g} [" in row and "| 3 |" in row
    assert (tmp_path / "out" / "report.md").is_file() and (
        tmp_path / "out" / "eval_return_mean.png"
    ).stat().st_size > 10_000
    records = [load_run_record(path, ("eval/return_mean",)) for path in find_runs([root])]
    group = group_runs(records)["algo.lr=0.002"]
    curve = group_curve(group, "eval/return_mean", reps=300)
    assert curve.x.tolist() == [128.0, 256.0, 384.0, 512.0]
    histories = np.array(
        [[h["return_mean"] for h in summaries[n]["eval_history"]] for n in ("a0", "a1", "a2")]
    )
    assert np.allclose(curve.mean, histories.mean(0), atol=1e-4)
    assert (curve.low <= curve.mean + 1e-6).all() and (curve.mean <= curve.high + 1e-6).all()
    seconds = group_curve(group, "eval/return_mean", axis="train_seconds", reps=100)
    assert seconds is not None and (np.diff(seconds.x) > 0).all()


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_and_bad_paths(runs, tmp_path):
    root, _ = runs
    done = script_server.run(
        ROOT / "scripts" / "report.py",
        str(root / "a0"),
        str(root / "a1"),
        "--out",
        str(tmp_path),
        "--reps",
        "100",
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert "| smoke | 2 |" in done.stdout
    with pytest.raises(ConfigError, match="does not exist"):
        find_runs([tmp_path / "missing"])
    with pytest.raises(ConfigError, match="no run directory"):
        find_runs([tmp_path])
