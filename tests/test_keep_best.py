"""``eval.keep_best`` (the best-evaluated policy in ``checkpoints/best.pt``) and ``eval.env_kwargs``
(an evaluation env with its own constructor arguments, e.g. the DC-motor swing-up's starts)."""

from __future__ import annotations

import pytest

from rltorch.errors import ConfigError
from rltorch.training import compose_config, load_run, train
from rltorch.training.evaluation import evaluate
from rltorch.training.parts import build_parts
from rltorch.training.state import best_eval, eval_score

SMOKE = ["experiment=smoke", "logger=quiet", "train.num_threads=1", "seed=1", "eval.every=256"]


def greedy_return(parts, cfg) -> float:
    return evaluate(
        parts.eval_env, parts.algorithm.eval_policy, max_steps=parts.info.max_steps, seed=cfg.eval.seed
    ).return_mean


@pytest.mark.slow
def test_best_pt_holds_the_policy_of_the_best_evaluation(tmp_path):
    cfg = compose_config([*SMOKE, "eval.keep_best=true"])
    summary = train(cfg, tmp_path / "run")
    history = summary["eval_history"]
    returns = [entry["return_mean"] for entry in history]
    assert len(history) == 8 and len(set(returns)) > 1
    best = max(history, key=lambda entry: entry["return_mean"])
    assert summary["best"]["env_steps"] == best["env_steps"]
    assert summary["best"]["return_mean"] == best["return_mean"]
    assert (tmp_path / "run" / "checkpoints" / "best.pt").is_file()
    # re-evaluating the restored policies reproduces their recorded evaluations exactly
    best_cfg, best_parts = load_run(tmp_path / "run", best=True)
    assert greedy_return(best_parts, best_cfg) == pytest.approx(best["return_mean"], abs=1e-4)
    final_cfg, final_parts = load_run(tmp_path / "run")
    assert greedy_return(final_parts, final_cfg) == pytest.approx(returns[-1], abs=1e-4)


@pytest.mark.slow
def test_without_keep_best_there_is_no_best_policy(tmp_path):
    summary = train(compose_config(SMOKE), tmp_path / "run")
    assert summary["best"] is None and not (tmp_path / "run" / "checkpoints" / "best.pt").exists()
    with pytest.raises(ConfigError, match="keep_best"):
        load_run(tmp_path / "run", best=True)


def test_the_score_ranks_success_before_return_and_skips_nan():
    low = {"return_mean": -10.0, "success_rate": 0.5}
    high = {"return_mean": -100.0, "success_rate": 1.0}
    assert eval_score(high) > eval_score(low)
    assert best_eval([low, high, {"return_mean": -90.0, "success_rate": 1.0}])["return_mean"] == -90.0
    tie = [{"return_mean": -5.0}, {"return_mean": -5.0}]
    assert best_eval(tie) is tie[0]
    assert best_eval([{"return_mean": float("nan")}, {"return_mean": -1e9}])["return_mean"] == -1e9
    assert best_eval([]) is None


def test_eval_env_kwargs_reach_only_the_evaluation_env():
    cfg = compose_config(
        [
            "experiment=dc_motor_actor_critic",
            "eval.env_kwargs={random_start: false, start_spread: [0.2, 1.0]}",
        ]
    )
    parts = build_parts(cfg, env_seed=0)
    assert parts.env.base_env.random_start and parts.env.base_env.start_spread is None
    assert not parts.eval_env.base_env.random_start
    assert parts.eval_env.base_env.start_spread.tolist() == pytest.approx([0.2, 1.0])
    assert parts.info.has_success


def test_bad_eval_env_kwargs_name_the_key():
    cfg = compose_config(["experiment=smoke", "+eval.env_kwargs.bogus=1"])
    with pytest.raises(ConfigError, match="eval.env_kwargs"):
        build_parts(cfg, env_seed=0)
    cfg = compose_config(["experiment=dc_motor_actor_critic", "eval.env_kwargs.start_spread=[1]"])
    with pytest.raises(ConfigError, match=r"evaluation env \(env.kwargs \+ eval.env_kwargs\): start_spread"):
        build_parts(cfg, env_seed=0)


def test_success_rate_is_exact_so_a_stop_rule_of_0_95_fires_at_19_of_20():
    import torch

    from rltorch.training.evaluation import EvalResult

    successes = torch.tensor([True] * 19 + [False])
    result = EvalResult(torch.zeros(20), torch.full((20,), 50), wall_time_s=0.0, successes=successes)
    assert result.success_rate == 0.95 and result.success_rate >= 0.95
    assert float(successes.float().mean()) < 0.95  # the float32 mean the loop used before
