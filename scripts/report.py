"""Reports across seeds from a checkout: ``python scripts/report.py RUN_DIR_OR_SWEEP...``, the same
command as the installed ``rltorch-report`` (:mod:`rltorch.cli`)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rltorch.cli import report  # noqa: E402

if __name__ == "__main__":
    sys.exit(report())
