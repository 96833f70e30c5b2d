"""The console commands: ``rltorch-train`` (the Hydra training app), ``rltorch-report`` and ``rltorch-judge``.

``rltorch-train [group=option ...] [key=value ...]``: see ``--help`` for the groups and examples,
:mod:`rltorch.algorithms.schemas` and :mod:`rltorch.training.config` for every key. ``--help``,
``--cfg job`` and composition errors answer before torch is imported. Resume a killed run in its
own directory with ``resume=<run_dir>`` (its saved config is used; plain ``key=value`` overrides on
top, e.g. ``train.total_steps``, are applied). The configs ship inside the package
(``rltorch/conf``); add a directory of your own with ``--config-dir DIR`` (Hydra's search path).
``scripts/train.py`` and ``scripts/report.py`` are the same commands from a checkout.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from rltorch.errors import ConfigError
from rltorch.training import register_configs, register_resolvers

register_configs()
register_resolvers()
log = logging.getLogger("rltorch.train")

GROUPS = ("env", "algo", "approximator", "actor", "model", "logger", "experiment")


def resumed_config(cfg: DictConfig) -> DictConfig:
    """The run directory's own config, with this command's plain key overrides on top."""
    from rltorch.training import load_run_config

    saved = load_run_config(cfg.resume)
    overrides = [o for o in HydraConfig.get().overrides.task if not o.startswith("resume=")]
    groups = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") in GROUPS]
    if groups:
        raise ConfigError(f"resume cannot change config groups ({groups}); start a new run instead")
    try:
        for override in overrides:
            key, _, value = override.partition("=")
            OmegaConf.update(saved, key.lstrip("+"), OmegaConf.create({"v": value}).v if value else None)
    except OmegaConfBaseException as error:
        raise ConfigError(f"resume override {override!r}: {str(error).splitlines()[0]}") from None
    saved.resume = cfg.resume
    return saved


def only_hydra_files(run_dir) -> bool:
    """True when Hydra's own files (``.hydra/``, the job log) are all the directory holds."""
    path = Path(run_dir)
    return path.is_dir() and all(p.name in (".hydra", "train.log") for p in path.iterdir())


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def train(cfg: DictConfig) -> dict | float:
    """One run; returns its summary, or with ``objective=`` that summary value (what a sweeper maximizes)."""
    run_dir = HydraConfig.get().runtime.output_dir
    from rltorch.training import train as train_run  # torch and TorchRL load here, after composition
    from rltorch.training.app import objective_value
    from rltorch.training.signals import Preempted, hand_on, in_scheduled_job

    fresh = not cfg.resume and only_hydra_files(run_dir)
    requeued = not cfg.resume and in_scheduled_job() and (Path(run_dir) / "config.yaml").is_file()
    if requeued:
        log.info("requeued job: continuing the run in %s", run_dir)
    try:
        if cfg.resume:
            cfg = resumed_config(cfg)
        summary = train_run(cfg, run_dir, resume=bool(cfg.resume) or requeued)
        value = objective_value(summary, cfg.objective) if cfg.get("objective") else None
    except Preempted as stop:
        print(
            f"stopped: {stop.name} at step {stop.step}, checkpoint {stop.checkpoint} written "
            f"{time.monotonic() - stop.received_at:.2f} s after the signal; continue with resume={run_dir}",
            file=sys.stderr,
            flush=True,
        )
        hand_on(stop)
    except ConfigError as error:
        if fresh and only_hydra_files(run_dir):
            shutil.rmtree(run_dir, ignore_errors=True)  # a bad input leaves no half-made run directory
        print(f"error: {error}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    evaluation = summary["eval"]
    status = "DIVERGED" if summary["diverged"] else "done"
    print(
        f"{status}: {summary['env_steps']} env steps, {summary['updates']} updates, "
        f"{summary['wall_time_s']:.1f} s; eval return {evaluation['return_mean']:.2f} "
        f"+- {evaluation['return_std']:.2f} over {evaluation['episodes']} episodes"
    )
    if summary.get("judged"):
        judged = summary["judged"]
        success = "" if judged["success_rate"] is None else f", success rate {judged['success_rate']:.3f}"
        print(
            f"judged ({judged['policy']} policy, {judged['episodes']} unseen episodes, seed {judged['seed']}): "
            f"return {judged['return_mean']:.2f} +- {judged['return_std']:.2f}{success}"
        )
    print(f"run directory: {summary['run_dir']}", flush=True)
    if value is not None:
        print(f"objective {cfg.objective}: {value:.4f}", flush=True)
        return value
    return summary


REPORT_HELP = """Reports across seeds: learning curves with 95 % bootstrap intervals and final results by IQM.

    rltorch-report RUN_DIR_OR_SWEEP... [--out results/report] [--tags eval/return_mean eval/success_rate]

Runs are grouped by their config without the seed (see ``rltorch.report``); writes
``<out>/report.md`` (a Markdown table per tag: IQM with its 95 % CI, mean, range, env steps,
training seconds) and one PNG per tag (mean and interval against env steps and training time),
and prints the Markdown. Needs the ``report`` extra (rliable).
"""


def report() -> int:
    parser = argparse.ArgumentParser(
        description=REPORT_HELP, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "paths", nargs="+", help="run directories or directories holding them (a multirun sweep)"
    )
    parser.add_argument("--out", default="results/report", help="where report.md and the figures go")
    parser.add_argument("--tags", nargs="+", default=["eval/return_mean"], help="scalar tags to report")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    args = parser.parse_args()
    try:
        import rliable  # noqa: F401  (rltorch.report imports it where it computes)

        from rltorch.report import report as write_report
    except ImportError as error:
        print(
            f"error: rltorch-report needs the report extra (pip install -e .[report]): {error}",
            file=sys.stderr,
        )
        return 2
    try:
        print(write_report(args.paths, args.out, tuple(args.tags), reps=args.reps))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


def judge() -> int:
    """``rltorch-judge RUN_DIR... [--best] [--episodes N] [--seed S] [--json]``: each run's policy on
    unseen starts / goals (:func:`rltorch.training.judge.judge_run`), one table row per run."""
    parser = argparse.ArgumentParser(description=judge.__doc__)
    parser.add_argument("run_dirs", nargs="+", help="run directories (config.yaml and checkpoints/)")
    parser.add_argument(
        "--best", action="store_true", help="the kept policy (checkpoints/best.pt of eval.keep_best)"
    )
    parser.add_argument("--episodes", type=int, default=100, help="judged episodes (unseen starts or goals)")
    parser.add_argument(
        "--seed", type=int, default=50_000, help="seed of the judged env (not the run's eval.seed)"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per run instead of a table")
    args = parser.parse_args()
    from rltorch.training.judge import judge_run  # torch loads here

    if not args.json:
        print("| run | policy | env | episodes (seed) | return mean | return std | success rate |")
        print("|---|---|---|---:|---:|---:|---:|")
    try:
        for run_dir in args.run_dirs:
            row = judge_run(run_dir, best=args.best, episodes=args.episodes, seed=args.seed)
            if args.json:
                print(json.dumps(row), flush=True)
                continue
            success = "" if row["success_rate"] is None else f"{row['success_rate']:.3f}"
            print(
                f"| {row['run_dir']} | {row['policy']} | {row['env']} | {row['episodes']} ({row['seed']}) | "
                f"{row['return_mean']:.2f} | {row['return_std']:.2f} | {success} |",
                flush=True,
            )
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0
