"""What the per-process benchmarks share: run one learner in a fresh single-threaded process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_worker(script: str, learner: str, seed: int, max_steps: int, extra: tuple[str, ...] = ()) -> dict:
    """``python <script> --worker <learner> --seed S --max-steps N [extra] --result F`` in a new
    process (one thread, warnings off, stdout discarded); returns the JSON it wrote to F."""
    with tempfile.TemporaryDirectory() as tmp:
        result_file = Path(tmp) / "result.json"
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
        command = [sys.executable, script, "--worker", learner, "--seed", str(seed)]
        command += ["--max-steps", str(max_steps), *extra, "--result", str(result_file)]
        subprocess.run(
            command, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        return json.loads(result_file.read_text())


def fmt(value, spec: str) -> str:
    """``value`` formatted, or ``never`` for a goal not reached."""
    return "never" if value is None else format(value, spec)
