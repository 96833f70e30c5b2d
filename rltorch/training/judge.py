"""Judging a trained run on start states (or goals) that neither its training nor its stopping rule
saw: the newest checkpoint's (or ``best.pt``'s) greedy policy, ``episodes`` episodes of a fresh
evaluation env (the run's ``env`` with its ``eval.env_kwargs``, ``eval.max_steps`` and success
rule ``eval.success``) seeded with ``seed`` (50,000 by
default, as the benchmarks' judges; training seeds its copies from ``seed`` + env steps and the
stopping evaluations use ``eval.seed``)."""

from __future__ import annotations

from pathlib import Path

from rltorch.envs.build import build_env
from rltorch.errors import ConfigError
from rltorch.training.evaluation import eval_options, evaluate
from rltorch.training.state import load_run

JUDGE_SEED = 50_000


def judge_policy(cfg, parts, *, episodes: int = 100, seed: int = JUDGE_SEED) -> dict:
    """The judged return (mean, std) and success rate (goal envs) of ``parts``' greedy policy on
    ``episodes`` episodes of a fresh evaluation env seeded with ``seed``."""
    if int(episodes) < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    if int(seed) == int(cfg.eval.seed):
        raise ConfigError(f"seed={seed} is the run's eval.seed, which its stopping rule saw; pick another")
    env = build_env(
        cfg.env,
        num_envs=int(episodes),
        seed=int(seed),
        device=cfg.train.device,
        discrete=parts.info.discrete,
        algorithm=cfg.algo.name,
        kwargs_override=dict(cfg.eval.get("env_kwargs") or {}),
        max_steps=cfg.eval.get("max_steps"),
    )
    try:
        result = evaluate(
            env, parts.algorithm.eval_policy, seed=int(seed), **eval_options(cfg.eval, parts.info)
        )
    finally:
        env.close()
    return {"env": cfg.env.name, "seed": int(seed), **result.as_dict(), "success_rate": result.success_rate}


def judge_run(
    run_dir: str | Path, *, best: bool = False, episodes: int = 100, seed: int = JUDGE_SEED
) -> dict:
    """:func:`judge_policy` of a run directory's newest checkpoint (or ``best.pt``)."""
    if int(episodes) < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    cfg, parts = load_run(run_dir, best=best)
    row = judge_policy(cfg, parts, episodes=episodes, seed=seed)
    return {"run_dir": str(run_dir), "policy": "best.pt" if best else "newest checkpoint", **row}
