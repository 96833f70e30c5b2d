"""Reports across seeds: learning curves with bootstrap intervals and final results by IQM.

Runs (directories holding ``summary.json``, found recursively, so a Hydra multirun sweep works)
are grouped by their config without the seed. For each group and a scalar tag read from the
runs' TensorBoard event files (default ``eval/return_mean``): the mean curve and a 95 %
percentile-bootstrap interval over seeds, against env steps and against training wall time
(evaluation excluded, from ``summary.json``'s evaluation history), and the final value's
interquartile mean (IQM: the mean of the middle 50 % of runs) with its 95 % interval, as
Agarwal et al. 2021 recommend; the intervals and the IQM are rliable's (stratified bootstrap over
runs; one task here, so the strata are the group's runs; imported where they are computed: rliable
brings SciPy, arch and pandas, 2 s). ``scripts/report.py`` is the CLI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rltorch.errors import ConfigError

IGNORED_KEYS = ("seed", "resume", "eval.seed")  # what differs between seeds of one configuration


@dataclass
class RunRecord:
    path: Path
    config: dict[str, object]
    summary: dict
    scalars: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # tag -> (steps, values)

    @property
    def seed(self) -> int:
        return int(self.config.get("seed", 0))

    def train_seconds(self, steps: np.ndarray) -> np.ndarray:
        """Training wall time (evaluation excluded) at env steps ``steps``, from the evaluation history."""
        history = self.summary.get("eval_history", [])
        known_steps = np.array([0.0] + [h["env_steps"] for h in history])
        known_seconds = np.array([0.0] + [h["train_wall_time_s"] for h in history])
        return np.interp(steps, known_steps, known_seconds)


def find_runs(paths) -> list[Path]:
    """Every run directory (one holding ``summary.json``) at or below ``paths``."""
    found = []
    for path in map(Path, paths):
        if not path.exists():
            raise ConfigError(f"report: {path} does not exist")
        if (path / "summary.json").is_file():
            found.append(path)
        else:
            found += sorted(p.parent for p in path.rglob("summary.json"))
    if not found:
        raise ConfigError(f"report: no run directory (with summary.json) under {[str(p) for p in paths]}")
    return sorted(set(found))


def load_run_record(path: Path, tags: tuple[str, ...]) -> RunRecord:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from rltorch.training.logging import flatten_config
    from rltorch.training.rundir import read_run_config, read_summary

    summary = read_summary(path / "summary.json")
    config = flatten_config(read_run_config(path / "config.yaml"))
    record = RunRecord(path, config, summary)
    events_dir = path / "tensorboard"
    if events_dir.is_dir():
        check_event_files(events_dir)
        events = EventAccumulator(str(events_dir), size_guidance={"scalars": 0})
        events.Reload()
        available = set(events.Tags().get("scalars", []))
        for tag in tags:
            if tag in available:
                items = events.Scalars(tag)
                record.scalars[tag] = (
                    np.array([e.step for e in items], float),
                    np.array([e.value for e in items]),
                )
    for tag in tags:  # runs logged without TensorBoard: the evaluation history of summary.json
        key = tag.removeprefix("eval/")
        history = summary.get("eval_history", [])
        if tag not in record.scalars and tag.startswith("eval/") and history and key in history[0]:
            record.scalars[tag] = (
                np.array([h["env_steps"] for h in history], float),
                np.array([h[key] for h in history], float),
            )
        judged = summary.get("judged") or {}
        key = tag.removeprefix("judged/")
        if tag not in record.scalars and tag.startswith("judged/") and judged.get(key) is not None:
            record.scalars[tag] = (np.array([summary["env_steps"]], float), np.array([judged[key]], float))
    return record


def check_event_files(directory: Path) -> None:
    """Each non-empty ``events.out.tfevents.*`` file must open with a readable record (one a kill
    truncated at its end is fine: TensorBoard reads up to the cut); else one ConfigError naming it."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    for path in sorted(directory.glob("events.out.tfevents.*")):
        if path.stat().st_size and next(iter(EventFileLoader(str(path)).Load()), None) is None:
            raise ConfigError(
                f"report: {path} is not a readable TensorBoard event file (corrupt); move it out of the "
                f"run directory to report the rest"
            )


def group_runs(records: list[RunRecord]) -> dict[str, list[RunRecord]]:
    """Runs grouped by config without :data:`IGNORED_KEYS`; a group's label lists the keys that
    tell the groups apart (``experiment`` when there is one group)."""

    def key_of(record):
        return tuple(sorted((k, str(v)) for k, v in record.config.items() if k not in IGNORED_KEYS))

    groups: dict[tuple, list[RunRecord]] = {}
    for record in records:
        groups.setdefault(key_of(record), []).append(record)
    if len(groups) == 1:
        (only,) = groups.values()
        return {str(only[0].config.get("experiment", "runs")): sorted(only, key=lambda r: r.seed)}
    differing = sorted({k for key in groups for k, _ in key if len({dict(g).get(k) for g in groups}) > 1})
    labels = {}
    for key, members in groups.items():
        values = dict(key)
        labels[" ".join(f"{k}={values.get(k)}" for k in differing)] = sorted(members, key=lambda r: r.seed)
    return labels


def _interval(values: np.ndarray, aggregate, reps: int, seed: int) -> tuple[float, float, float]:
    """aggregate(values) and rliable's 95 % stratified-bootstrap interval; values [runs]."""
    from rliable import library as rly

    np.random.seed(seed)  # rliable draws from numpy's global generator
    point, interval = rly.get_interval_estimates(
        {"x": values.reshape(-1, 1)}, lambda scores: np.array([aggregate(scores)]), reps=reps
    )
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def iqm(scores: np.ndarray) -> float:
    from rliable import metrics

    return float(metrics.aggregate_iqm(scores))


def mean(scores: np.ndarray) -> float:
    return float(np.mean(scores))


@dataclass
class Curve:
    x: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def group_curve(
    members: list[RunRecord], tag: str, *, axis: str = "env_steps", reps: int = 500
) -> Curve | None:
    """Mean and 95 % bootstrap interval over seeds of ``tag`` on a common grid of ``axis``
    (``env_steps`` or ``train_seconds``); each run is interpolated linearly within its own range,
    and a grid point counts only where every run has data."""
    curves = []
    for record in members:
        if tag not in record.scalars:
            return None
        steps, values = record.scalars[tag]
        x = steps if axis == "env_steps" else record.train_seconds(steps)
        curves.append((x, values))
    start = max(float(x[0]) for x, _ in curves)
    stop = min(float(x[-1]) for x, _ in curves)
    if stop < start:
        return None
    grid = np.unique(np.concatenate([x[(x >= start) & (x <= stop)] for x, _ in curves]))
    table = np.stack([np.interp(grid, x, values) for x, values in curves])  # [runs, points]
    rows = [_interval(table[:, j], mean, reps, seed=j) for j in range(grid.size)]
    point, low, high = (np.array(column) for column in zip(*rows, strict=True))
    return Curve(grid, point, low, high)


def final_values(members: list[RunRecord], tag: str) -> np.ndarray:
    return np.array([record.scalars[tag][1][-1] for record in members if tag in record.scalars])


def results_table(groups: dict[str, list[RunRecord]], tag: str, *, reps: int = 2000) -> str:
    """Markdown: per group, seeds, the final ``tag`` (IQM [95 % CI], mean, min-max), env steps and
    training seconds at the end (median)."""
    lines = [
        f"| group | seeds | final {tag}: IQM [95% CI] | mean | min - max | env steps (median) | train s (median) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, members in groups.items():
        values = final_values(members, tag)
        if values.size == 0:
            continue
        point, low, high = _interval(values, iqm, reps, seed=0)
        steps = np.median([m.summary["env_steps"] for m in members])
        seconds = np.median([m.summary["train_wall_time_s"] for m in members])
        lines.append(
            f"| {label} | {values.size} | {point:.3g} [{low:.3g}, {high:.3g}] | {values.mean():.3g} | "
            f"{values.min():.3g} - {values.max():.3g} | {steps:,.0f} | {seconds:.1f} |"
        )
    return "\n".join(lines)


def curves_figure(groups: dict[str, list[RunRecord]], tag: str, *, reps: int = 500):
    """Two panels: ``tag`` against env steps and against training seconds, a band per group."""
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for label, members in groups.items():
        for ax, axis in zip(axes, ("env_steps", "train_seconds"), strict=True):
            curve = group_curve(members, tag, axis=axis, reps=reps)
            if curve is None:
                continue
            line = ax.plot(curve.x, curve.mean, label=f"{label} ({len(members)} seeds)")[0]
            ax.fill_between(curve.x, curve.low, curve.high, color=line.get_color(), alpha=0.25)
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel("training seconds (evaluation excluded)")
    axes[0].set_ylabel(f"{tag} (mean, 95% bootstrap CI)")
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    return figure


def report(paths, out: str | Path, tags: tuple[str, ...] = ("eval/return_mean",), reps: int = 2000) -> str:
    """Loads, groups and reports the runs at ``paths``; writes ``<out>/report.md`` and one PNG per
    tag; returns the Markdown."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = [load_run_record(path, tags) for path in find_runs(paths)]
    groups = group_runs(records)
    sections = [f"# Report over {len(records)} runs in {len(groups)} groups\n"]
    for tag in tags:
        figure = curves_figure(groups, tag, reps=max(reps // 4, 100))
        name = tag.replace("/", "_") + ".png"
        figure.savefig(out / name, dpi=120)
        sections += [f"## {tag}\n", results_table(groups, tag, reps=reps), f"\n![{tag}]({name})\n"]
    text = "\n".join(sections)
    (out / "report.md").write_text(text)
    return text
