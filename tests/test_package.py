"""The package installs and runs outside a checkout: a wheel of this tree, installed into a fresh
venv (with the constraints file), answers ``rltorch-train --help``, trains a 512-step smoke run and
reports and judges it with ``rltorch-report`` and ``rltorch-judge``, from a directory that holds no checkout (the configs ship inside
the package). The venv borrows this interpreter's installed dependencies through a ``.pth`` line
instead of downloading them again, and has no pip of its own (this interpreter's pip installs into
it with ``--python``); the rltorch it imports is the wheel's."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.slow, pytest.mark.subprocess]


def _run(args: list, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    result = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert result.returncode == 0, f"{args}: {result.stderr[-3000:]}"
    return result


@pytest.mark.timeout(600)
def test_a_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    wheels = tmp_path / "wheels"
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
        ],
        ROOT,
    )
    wheel = next(wheels.glob("rltorch-*.whl"))
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path)
    python = venv / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path)
    (Path(purelib.stdout.strip()) / "borrowed_dependencies.pth").write_text(
        "\n".join(site.getsitepackages()) + "\n"
    )
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "-q",
            "--no-deps",
            "-c",
            str(ROOT / "constraints.txt"),
            str(wheel),
        ],
        tmp_path,
    )

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = _run([str(python), "-c", "import rltorch; print(rltorch.__file__)"], elsewhere).stdout.strip()
    assert Path(where).is_relative_to(venv), where
    helped = _run([str(venv / "bin" / "rltorch-train"), "--help"], elsewhere)
    assert "experiment" in helped.stdout and "rltorch-train" in helped.stdout
    run_dir = elsewhere / "run"
    trained = _run(
        [
            str(venv / "bin" / "rltorch-train"),
            "experiment=smoke",
            "train.total_steps=512",
            "logger=quiet",
            f"hydra.run.dir={run_dir}",
        ],
        elsewhere,
    )
    assert "done: 512 env steps" in trained.stdout
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] == 512
    reported = _run(
        [
            str(venv / "bin" / "rltorch-report"),
            str(run_dir),
            "--out",
            str(elsewhere / "report"),
            "--reps",
            "50",
        ],
        elsewhere,
    )
    assert "| smoke |" in reported.stdout
    judged = _run([str(venv / "bin" / "rltorch-judge"), str(run_dir), "--episodes", "4", "--json"], elsewhere)
    assert json.loads(judged.stdout.strip().splitlines()[-1])["episodes"] == 4
