"""Reports across seeds: learning curves with 95 % bootstrap intervals and final results by IQM.

    python scripts/report.py RUN_DIR_OR_SWEEP... [--out results/report] [--tags eval/return_mean eval/success_rate]

Runs are grouped by their config without the seed (see ``rltorch.report``); writes
``<out>/report.md`` (a Markdown table per tag: IQM with its 95 % CI, mean, range, env steps,
training seconds) and one PNG per tag (mean and interval against env steps and training time),
and prints the Markdown. Needs the ``report`` extra (rliable).
"""

from __future__ import annotations

import argparse
import sys

from rltorch.errors import ConfigError


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "paths", nargs="+", help="run directories or directories holding them (a multirun sweep)"
    )
    parser.add_argument("--out", default="results/report", help="where report.md and the figures go")
    parser.add_argument("--tags", nargs="+", default=["eval/return_mean"], help="scalar tags to report")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    args = parser.parse_args()
    try:
        from rltorch.report import report
    except ImportError as error:
        print(
            f"error: scripts/report.py needs the report extra (pip install -e .[report]): {error}",
            file=sys.stderr,
        )
        return 2
    try:
        print(report(args.paths, args.out, tuple(args.tags), reps=args.reps))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
