"""The online actor-critic on the DC-motor pendulum (deck 000's swing-up): the preset composes with
fuzzy actor and critic, and a short seeded run raises the evaluation return far above the zero
policy's (the untrained actor, h = 0) on the same evaluation starts. The swing-up benchmark itself
is scripts/bench_dc_motor_actor_critic.py."""

from __future__ import annotations

import pytest

from rltorch.training import compose_config, train
from rltorch.training.evaluation import eval_options, evaluate
from rltorch.training.parts import build_parts

PRESET = ["experiment=dc_motor_actor_critic", "logger=quiet", "train.num_threads=1"]
# Measured (the preset's evaluation: 64 starts near hanging down, eval.env_kwargs, 5 s each; the
# zero policy returns -48,816): the learned mean policy's cost as a fraction of the zero policy's,
# seeds 0 / 1 / 2, is 0.11 / 0.22 / 0.17 after 600k env steps (7-8 s of training on one thread;
# 1M steps: 0.18 / 0.16 / 0.17), and 0.84 / 0.75 / 0.86 after 400k (still swinging up). The bound
# asks seed 0 for less than 40 % of the zero policy's cost after 600k.
ZERO_FRACTION = 0.4
SHORT = ["train.total_steps=600000", "eval.every=0", "checkpoint.every=0", "seed=0"]


def test_preset_composes():
    cfg = compose_config(PRESET)
    assert cfg.env.name == "dc_motor_pendulum"
    assert cfg.algo.name == "actor_critic" and cfg.algo.actor_rule in ("cacla", "deck", "cacla_var")
    assert cfg.actor.name == "fuzzy" and cfg.approximator.name == "fuzzy"
    assert cfg.env.kwargs.random_start is True
    assert cfg.eval.keep_best and list(cfg.eval.env_kwargs.start_spread) == [0.2, 1.0]
    # the kept policy is chosen by the judge's rule: inside the target set from 3 s to the end of 5 s
    assert (cfg.eval.max_steps, cfg.eval.success, cfg.eval.success_from) == (1000, "held", 600)
    assert cfg.algo.actor_odd


@pytest.mark.slow
def test_short_run_beats_zero_policy(tmp_path):
    cfg = compose_config([*PRESET, *SHORT])
    parts = build_parts(cfg, env_seed=int(cfg.seed))
    zero = evaluate(
        parts.eval_env, parts.algorithm.eval_policy, seed=cfg.eval.seed, **eval_options(cfg.eval, parts.info)
    ).return_mean
    summary = train(cfg, tmp_path / "run")
    learned = summary["eval"]["return_mean"]
    assert learned > ZERO_FRACTION * zero, (learned, zero)
