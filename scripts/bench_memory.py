"""Benchmark: resident memory against env steps over long runs; a Markdown table per run.

    python scripts/bench_memory.py                                   # online (5M env steps) and replay (300k)
    python scripts/bench_memory.py --runs fetch_push --steps 1000000  # FetchPush + HER, 1M-transition buffer
    python scripts/bench_memory.py --runs replay --steps 300000 --every 25000
    python scripts/bench_memory.py --runs fetch_push --override algo.updates_per_step=0.02  # 1/10 of the updates

Each run trains its preset in this process (``logger=quiet``, checkpoints every quarter of the run,
one thread) and samples, every ``--every`` env steps at a batch boundary: the process's resident
set (``/proc/self/statm``), and for a replay learner the bytes its storage holds
(:func:`buffer_bytes`) against ``capacity x bytes per transition``. Reported per run: the table,
the growth of the resident set from the first sample after a quarter of the run (past the first
checkpoint, figures and lazy imports) and after the buffer is full (issue 22's bound: < 2 %), the buffer's bytes against its capacity (within 10 %), and
the run directory's size on disk.

Runs: ``online`` = ``experiment=dc_motor_actor_critic`` (CACLA, 256 copies, no buffer), ``replay``
= the main job (MLP Q-learning, a 100,000-transition buffer, the torch pendulum), ``fetch_push`` =
``experiment=fetch_push`` (DDPG + HER, 1M transitions; needs the ``fetch`` packages).
Writes results/bench_memory.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RUNS = {
    "online": (["experiment=dc_motor_actor_critic"], 5_000_000),
    "replay": ([], 300_000),
    "fetch_push": (["experiment=fetch_push"], 1_000_000),
}
PAGE = os.sysconf("SC_PAGE_SIZE")


def resident_mib() -> float:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * PAGE / 2**20


def children_mib() -> float:
    """Resident set of this process's descendants (an async collector's worker, its env processes)."""
    total, stack = 0.0, [os.getpid()]
    while stack:
        pid = stack.pop()
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as children:
                kids = [int(k) for k in children.read().split()]
        except OSError:
            continue
        for kid in kids:
            try:
                with open(f"/proc/{kid}/statm") as statm:
                    total += int(statm.read().split()[1]) * PAGE / 2**20
            except OSError:
                continue
            stack.append(kid)
    return total


def buffer_bytes(buffer) -> tuple[int, int, int, int]:
    """(stored transitions, bytes the storage's tensors hold, capacity, bytes of one transition) of a
    TorchRL replay buffer; TorchRL's lazy storage allocates all of its capacity at the first write."""
    storage = buffer.storage
    data = getattr(storage, "_storage", None)
    if data is None:
        return len(storage), 0, int(storage.max_size), 0
    leaves = list(data.values(True, True))
    held = sum(t.numel() * t.element_size() for t in leaves)
    one = sum(t[0].numel() * t.element_size() for t in leaves)
    return len(storage), int(held), int(storage.max_size), int(one)


def directory_mib(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 2**20


def run(name: str, steps: int, every: int, extra: list[str]) -> list[str]:
    import torch

    from rltorch.training import compose_config, train
    from rltorch.training import trainer as trainer_module

    overrides, _ = RUNS[name]
    cfg = compose_config(
        [
            *overrides,
            "logger=quiet",
            f"train.total_steps={steps}",
            f"checkpoint.every={max(steps // 4, 1)}",
            "train.num_threads=1",
            *extra,
        ]
    )
    torch.set_num_threads(1)
    samples: list[tuple[int, float, tuple | None, float, float]] = []
    advance = trainer_module.Trainer.advance
    start = time.perf_counter()

    def sampled(self, batch, collector):
        before = self.counters.env_steps
        advance(self, batch, collector)
        if self.counters.env_steps // every > before // every or not samples:
            buffer = self.algorithm.replay_buffer
            samples.append(
                (
                    self.counters.env_steps,
                    resident_mib(),
                    None if buffer is None else buffer_bytes(buffer),
                    time.perf_counter() - start,
                    children_mib(),
                )
            )
            env_steps, rss, held, seconds, workers = samples[-1]
            stored = "" if held is None else f", buffer {held[0]:,} stored"
            print(
                f"{name}: {env_steps:,} env steps, {rss:.0f} MiB (workers {workers:.0f}){stored}, {seconds:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    trainer_module.Trainer.advance = sampled
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = Path(tmp) / "run"
            train(cfg, run_dir)
            size = directory_mib(run_dir)
    finally:
        trainer_module.Trainer.advance = advance
    lines = [
        f"### {name}: {' '.join([*overrides, *extra]) or 'the main job'}, {steps:,} env steps",
        "",
        "| env steps | resident MiB | worker processes MiB | buffer: transitions stored | buffer storage MiB | s |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for env_steps, rss, held, seconds, workers in samples:
        stored = "-" if held is None else f"{held[0]:,}"
        mib = "-" if held is None else f"{held[1] / 2**20:.1f}"
        lines.append(f"| {env_steps:,} | {rss:.0f} | {workers:.0f} | {stored} | {mib} | {seconds:.0f} |")
    warm = [s for s in samples if s[0] >= steps // 4]  # after the first checkpoint, surfaces and imports
    full = [s for s in warm if s[2] is not None and s[2][0] >= s[2][2]]
    base = full[0] if full else (warm or samples)[0]
    end = samples[-1]
    growth = (end[1] - base[1]) / base[1] * 100
    what = f"once the buffer is full (env step {base[0]:,})" if full else f"from env step {base[0]:,}"
    lines += [
        "",
        f"Resident set {what}: {base[1]:.0f} MiB, at the end {end[1]:.0f} MiB: {growth:+.1f} % (bound < 2 %).",
    ]
    if base[4] > 0:
        worker_growth = (end[4] - base[4]) / base[4] * 100
        lines.append(
            f"Worker processes {what}: {base[4]:.0f} MiB, at the end {end[4]:.0f} MiB: {worker_growth:+.1f} %."
        )
    if end[2] is not None:
        stored, held, capacity, one = end[2]
        lines.append(
            f"Buffer: {stored:,} of {capacity:,} transitions stored; its storage holds {held / 2**20:.1f} MiB "
            f"against capacity x {one} bytes per transition = {capacity * one / 2**20:.1f} MiB "
            f"({held / max(capacity * one, 1) * 100:.0f} %)."
        )
    lines.append(f"Run directory on disk at the end: {size:.1f} MiB.")
    return lines


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", nargs="+", default=["online", "replay"], choices=list(RUNS))
    parser.add_argument("--steps", type=int, default=0, help="env steps per run (0: each run's default)")
    parser.add_argument(
        "--every", type=int, default=0, help="env steps between samples (0: a twentieth of the run)"
    )
    parser.add_argument(
        "--override", nargs="*", default=[], help="config overrides added to every run (key=value)"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "bench_memory.md")
    args = parser.parse_args(argv)
    out = [f"# Memory (`python scripts/bench_memory.py {' '.join(sys.argv[1:])}`)", ""]
    for name in args.runs:
        steps = args.steps or RUNS[name][1]
        lines = run(name, steps, args.every or max(steps // 20, 1), args.override)
        print("\n".join(lines), "\n", flush=True)
        out += [*lines, ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out))


if __name__ == "__main__":
    main()
