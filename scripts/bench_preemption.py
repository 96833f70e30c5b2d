"""Benchmark: what a stop signal costs, from the signal to the checkpoint on disk.

    python scripts/bench_preemption.py [experiment=fetch_push] [key=value ...] [--repeats 3]

Builds the run of the given overrides (default ``experiment=fetch_push``: DDPG + HER, a
1M-transition buffer), fills its replay buffer to capacity with copies of one collected batch's
transitions, then times what a preempted run does after its last batch: ``Trainer.save`` (the
TensorBoard flush, the tracker commit, the checkpoint written and fsynced, old ones pruned), and one
batch of collection and updates (the most a signal waits for before that). Prints one Markdown row.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("overrides", nargs="*", default=["experiment=fetch_push"])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    import torch

    from rltorch.training import compose_config
    from rltorch.training.collectors import build_collector, shutdown_collector
    from rltorch.training.logging import RunLogger
    from rltorch.training.metrics import Counters
    from rltorch.training.parts import build_parts
    from rltorch.training.trainer import Trainer

    cfg = compose_config([*args.overrides, "collector.backend=local", "logger.progress=false"])
    torch.set_num_threads(int(cfg.train.num_threads))
    parts = build_parts(cfg, env_seed=0)
    algorithm = parts.algorithm
    buffer = algorithm.replay_buffer
    with tempfile.TemporaryDirectory() as tmp:
        logger = RunLogger(Path(tmp), tensorboard=True, progress=False, total_steps=algorithm.budget(cfg))
        trainer = Trainer(cfg, Path(tmp), parts, logger, Counters(), [])
        collector = trainer.collector = build_collector(cfg, parts, random_frames=0)
        batches = iter(collector)
        trainer.advance(next(batches), collector)  # warm-up: the buffer's storage is allocated here
        batch_seconds = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            trainer.advance(next(batches), collector)
            batch_seconds.append(time.perf_counter() - start)
        if buffer is not None:
            data = algorithm.transitions(next(batches).reshape(-1))
            start = time.perf_counter()
            while len(buffer) < buffer._storage.max_size:
                buffer.extend(data)
            fill_s = time.perf_counter() - start
        save_seconds, sizes = [], []
        for _ in range(args.repeats):
            logger.scalars({"charts/bench": 1.0}, trainer.step)
            start = time.perf_counter()
            path = trainer.save()
            save_seconds.append(time.perf_counter() - start)
            sizes.append(path.stat().st_size)
            trainer.counters.env_steps += 1  # the next save is a new file, as in a run
        shutdown_collector(collector, int(cfg.train.num_threads))
        logger.close()
    print(
        "| overrides | buffer (transitions) | checkpoint | save: flush + write + fsync (s) | one batch (s) |"
        " buffer fill (s) |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| {' '.join(args.overrides)} | {len(buffer) if buffer is not None else 0:,} | "
        f"{max(sizes) / 2**20:,.0f} MiB | {statistics.median(save_seconds):.2f} (max {max(save_seconds):.2f}) | "
        f"{statistics.median(batch_seconds):.2f} | {fill_s if buffer is not None else 0:.1f} |"
    )


if __name__ == "__main__":
    main()
