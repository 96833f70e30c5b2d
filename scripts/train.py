"""The training app from a checkout: ``python scripts/train.py [group=option ...] [key=value ...]``,
the same command as the installed ``rltorch-train`` (:mod:`rltorch.cli`)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rltorch.cli import train  # noqa: E402

if __name__ == "__main__":
    train()
