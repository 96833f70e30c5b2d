"""Why the prototype averaging network drifts: train once, judge every checkpoint on unseen starts.

    python scripts/diagnose_prototype_drift.py NAME SEED STEPS [override ...] [--head-count C]

Trains ``experiment=averaging_prototype env=gym_pendulum`` plus the overrides (one thread),
checkpointing every 5,000 env steps, then for each checkpoint: the greedy policy's mean return on
the 100 unseen Pendulum-v1 starts of ``scripts/bench_averaging.py`` (and how many score < -400),
the perplexity exp(H(wbar)) of the mean weight over 2,000 fixed states (how many prototypes are in
use), the mean max_i w_i(x), and the total variation 1/2 sum_i |w_i(x) - w'_i(x)| to the previous
checkpoint's weights on the same states (how far the trunk moved). ``--head-count C`` builds the
loss with ``ApproxQLoss(head_count=C)`` (no config key reaches it). Appends one JSON line to
results/averaging/drift_runs.jsonl; the run directory is kept under /tmp/prototype_drift/.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

CHECKPOINT_EVERY = 5000


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("name")
    parser.add_argument("seed", type=int)
    parser.add_argument("steps", type=int)
    parser.add_argument("overrides", nargs="*")
    parser.add_argument("--head-count", type=float, default=0.0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    from bench_averaging import judge

    import rltorch.algorithms.approx_q as approx_q
    from rltorch.training import checkpoint as ckpt
    from rltorch.training import compose_config, train
    from rltorch.training.parts import build_parts
    from rltorch.training.state import restore

    if args.head_count:
        build_loss = approx_q.build_loss

        def counted(cfg_algo, value_network):
            loss = build_loss(cfg_algo, value_network)
            module = loss._q_module()
            loss.head_count = args.head_count
            loss.register_buffer("head_mass", torch.zeros(module.num_features, module.num_actions))
            return loss

        approx_q.build_loss = counted

    cfg = compose_config(
        ["experiment=averaging_prototype", "env=gym_pendulum", *args.overrides]
        + [
            f"seed={args.seed}",
            f"train.total_steps={args.steps}",
            "eval.every=1000",
            "eval.episodes=10",
            "logger=quiet",
            "logger.video=false",
            "logger.histograms_every=0",
            "logger.surfaces_every=0",
            "logger.progress=false",
            f"checkpoint.every={CHECKPOINT_EVERY}",
            "checkpoint.keep=1000",
            "train.num_threads=1",
        ]
    )
    run_dir = Path("/tmp/prototype_drift") / f"{args.name}-s{args.seed}"
    shutil.rmtree(run_dir, ignore_errors=True)
    started = time.perf_counter()
    summary = train(cfg, run_dir)
    wall = time.perf_counter() - started

    generator = torch.Generator().manual_seed(123)
    angle = torch.rand(2000, generator=generator) * 2 * math.pi - math.pi
    velocity = torch.rand(2000, generator=generator) * 16 - 8
    fixed = torch.stack([angle.cos(), angle.sin(), velocity], -1)
    parts = build_parts(cfg, env_seed=args.seed)
    algorithm = parts.algorithm
    module = algorithm.value_network.module
    rows, previous = [], None
    for path in ckpt.list_checkpoints(run_dir / "checkpoints"):
        restore(parts, ckpt.load_checkpoint(path), path, cfg)
        returns = judge(algorithm)
        with torch.no_grad():
            weights = module.features(algorithm.network_observation(fixed))
            usage = weights.mean(0)
            perplexity = float(torch.exp(-(usage * usage.clamp_min(1e-12).log()).sum()))
            moved = None if previous is None else float(0.5 * (weights - previous).abs().sum(-1).mean())
        previous = weights
        rows.append(
            {
                "env_steps": int(path.stem.rsplit("_", 1)[-1]),
                "judged": round(float(returns.mean()), 1),
                "judged_failed": int((returns < -400).sum()),
                "perplexity": round(perplexity, 1),
                "w_max": round(float(weights.max(-1).values.mean()), 3),
                "tv_to_previous": None if moved is None else round(moved, 3),
            }
        )
    history = [(int(e["env_steps"]), round(float(e["return_mean"]))) for e in summary["eval_history"]]
    out = {
        "name": args.name,
        "seed": args.seed,
        "steps": args.steps,
        "overrides": args.overrides,
        "head_count": args.head_count,
        "train_s": round(float(summary["train_wall_time_s"])),
        "wall_s": round(wall),
        "checkpoints": rows,
        "history": history,
    }
    print(json.dumps(out))
    out = ROOT / "results" / "averaging" / "drift_runs.jsonl"
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "a") as file:
        file.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
