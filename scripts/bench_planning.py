"""Benchmark: the full maze discount sweep and batched cleaning-robot Q-learning; prints a table.

    python scripts/bench_planning.py [--repeats 3]

Times (median of repeats) the deck-001 maze sweep (21 discounts x both backups, in-place, one
batched run per backup), exact Q-iteration of the same sweep, and cleaning-robot Q-learning with
E independent learners stepping together, reported as env steps per second and as the ratio to
one learner.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rltorch import lectures  # noqa: E402
from rltorch.planning import q_iteration  # noqa: E402


def timed(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=2000, help="Q-learning steps per learner")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"command: python {' '.join(sys.argv)}\ntorch {torch.__version__}, threads {torch.get_num_threads()}\n"
    )
    gammas = torch.linspace(0, 1, 21)
    problem = lectures.maze_problem("empty")
    rows = []
    seconds, _ = timed(lambda: q_iteration(problem.mdp, gammas, max_iterations=10_000), args.repeats)
    rows.append(("maze exact Q-iteration, 21 discounts (batched)", seconds, ""))
    for sweep in ("in_place", "synchronous"):
        seconds, result = timed(lambda s=sweep: lectures.maze_discount_sweep(gammas, sweep=s), args.repeats)
        iters = {u: int(result[u]["iterations"].sum()) for u in ("standard", "averaging")}
        rows.append(
            (
                f"maze sample-based DP sweep, 21 discounts x 2 backups, {sweep}",
                seconds,
                f"{iters['standard'] + iters['averaging']} member-iterations",
            )
        )
    base = None
    for learners in (1, 32, 1024):
        seconds, _ = timed(
            lambda n=learners: lectures.cleaning_robot_learning(num_steps=args.steps, learners=n),
            args.repeats,
        )
        rate = learners * args.steps / seconds
        base = base or rate
        rows.append(
            (
                f"cleaning robot Q-learning, {learners} learners x {args.steps} steps",
                seconds,
                f"{rate:,.0f} learner-steps/s ({rate / base:.1f}x one learner)",
            )
        )
    print("| benchmark | seconds | notes |\n|---|---:|---|")
    for name, seconds, note in rows:
        print(f"| {name} | {seconds:.2f} | {note} |")


if __name__ == "__main__":
    main()
