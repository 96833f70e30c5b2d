"""Benchmark: process start-up of the training app against ``python -c "import torch"``, side by side.

    python scripts/bench_startup.py                         # 5 rounds, the four Pendulum presets
    python scripts/bench_startup.py --rounds 3 --presets gym_pendulum_mlp
    python scripts/bench_startup.py --no-eager              # without the eager-imports column

Each round runs, one after another in fresh processes: ``python -c "import torch"`` (its process
wall time), then for each preset ``scripts/train.py experiment=P train.total_steps=1 logger=quiet``
(one batch) and reads ``startup_s`` from its summary.json: process start to the first env step
(imports, Hydra composition, building the envs and the algorithm, the collector). With
``--eager`` (default) the same run again with ``RLTORCH_EAGER_DYNAMO=1 RLTORCH_EAGER_IMPORTS=1``:
torch's compiler stack, MuJoCo and Ray imported as tensordict and TorchRL ask for them
(:mod:`rltorch.deferred_compiler` off), which is how the app started before. Reported: the median over rounds of each, and each start-up as a
multiple of the same rounds' median ``import torch`` (issue 21's goal: <= 1.5).

Writes the table to results/bench_startup.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ("gym_pendulum_mlp", "main", "pendulum_actor_critic", "pendulum_actor_critic_replay")
LABELS = {
    "gym_pendulum_mlp": "Q-learning, Pendulum-v1 (`experiment=gym_pendulum_mlp`)",
    "main": "Q-learning, torch pendulum (the main job)",
    "pendulum_actor_critic": "online actor-critic, Pendulum-v1",
    "pendulum_actor_critic_replay": "replay actor-critic, Pendulum-v1",
}


def import_torch_s() -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import torch"], check=True)
    return time.perf_counter() - start


def startup_s(preset: str, run_dir: Path, eager: bool) -> float:
    experiment = [] if preset == "main" else [f"experiment={preset}"]
    flag = "1" if eager else "0"
    env = {**os.environ, "RLTORCH_EAGER_DYNAMO": flag, "RLTORCH_EAGER_IMPORTS": flag}
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "train.py"),
            *experiment,
            "train.total_steps=1",
            "logger=quiet",
            f"hydra.run.dir={run_dir}",
        ],
        check=True,
        env=env,
        cwd=run_dir.parent,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return float(json.loads((run_dir / "summary.json").read_text())["startup_s"])


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--presets", nargs="+", default=list(PRESETS), choices=PRESETS)
    parser.add_argument(
        "--eager",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also each preset with RLTORCH_EAGER_DYNAMO=1 RLTORCH_EAGER_IMPORTS=1 (nothing deferred)",
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench_startup.md")
    args = parser.parse_args(argv)
    torch_s: list[float] = []
    times: dict[tuple[str, bool], list[float]] = {}
    modes = (False, True) if args.eager else (False,)
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(args.rounds):
            torch_s.append(import_torch_s())
            for preset in args.presets:
                for eager in modes:
                    run_dir = Path(tmp) / f"{preset}-{'eager' if eager else 'deferred'}-{round_}"
                    times.setdefault((preset, eager), []).append(startup_s(preset, run_dir, eager))
            print(f"round {round_ + 1}/{args.rounds}: import torch {torch_s[-1]:.2f} s", flush=True)
    base = statistics.median(torch_s)
    lines = [
        f'`python -c "import torch"`: median {base:.2f} s over {args.rounds} rounds '
        f"(min {min(torch_s):.2f}, max {max(torch_s):.2f}); torch {_version()}, {os.cpu_count()} CPUs.",
        "",
        "| preset | start-up s (median) | x import torch | "
        + ("nothing deferred s | x import torch |" if args.eager else ""),
        "|:---|---:|---:|" + ("---:|---:|" if args.eager else ""),
    ]
    rows = []
    for preset in args.presets:
        row = {
            "preset": preset,
            "startup_s": statistics.median(times[(preset, False)]),
            "import_torch_s": base,
        }
        cells = f"| {LABELS[preset]} | {row['startup_s']:.2f} | {row['startup_s'] / base:.2f} |"
        if args.eager:
            row["eager_startup_s"] = statistics.median(times[(preset, True)])
            cells += f" {row['eager_startup_s']:.2f} | {row['eager_startup_s'] / base:.2f} |"
        rows.append(row)
        lines.append(cells)
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(f"# Start-up (`python scripts/bench_startup.py --rounds {args.rounds}`)\n\n{text}\n")
    return rows


def _version() -> str:
    out = subprocess.run(
        [sys.executable, "-c", "import torch; print(torch.__version__)"], capture_output=True, text=True
    )
    return out.stdout.strip()


if __name__ == "__main__":
    main()
