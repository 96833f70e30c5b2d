"""The training app: learning, summaries, resume after SIGKILL, bad configs, divergence, launchers.

In-process runs go through ``compose_config`` + ``train`` (the same config the script composes);
the script itself runs in processes of its own where the process boundary matters (SIGKILL, exit
codes, multirun), forked from a warm interpreter (:mod:`script_server`); what a cold interpreter
imports is checked with real ones. Every run is seeded and short.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import script_server
import torch
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigAttributeError, ValidationError

from rltorch.envs.build import build_env, env_info
from rltorch.errors import ConfigError
from rltorch.exploration import EpsilonGreedy, EpsilonSchedule
from rltorch.training import checkpoint as ckpt
from rltorch.training import compose_config, train

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "train.py"
QUIET = ["logger=quiet", "experiment=smoke"]
SUMMARY_KEYS = {
    "experiment",
    "algo",
    "env",
    "seed",
    "env_steps",
    "updates",
    "wall_time_s",
    "train_wall_time_s",
    "eval_wall_time_s",
    "eval",
    "eval_history",
    "diverged",
    "run_dir",
}


def run_script(*args: str, timeout: float = 120, cold: bool = False) -> subprocess.CompletedProcess:
    """``python scripts/train.py *args``, forked from a warm interpreter (:mod:`script_server`), or
    ``cold``: a new interpreter (joblib's loky workers do not start from a forkserver's child)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    if cold:
        return subprocess.run(
            [sys.executable, str(SCRIPT), *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=ROOT,
            env=env,
        )
    return script_server.run(SCRIPT, *args, cwd=ROOT, env=env, timeout=timeout)


def last_line(text: str) -> str:
    return [line for line in text.splitlines() if line.strip()][-1]


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.mark.slow
def test_default_pendulum_learns_well_above_random(tmp_path):
    """The main job's algorithm: the greedy return climbs from about -1300 (random) past -300 in ~10 s."""
    cfg = compose_config(
        ["logger=quiet", "train.total_steps=12000", "train.stop_return=-250", "eval.every=1000"]
    )
    summary = train(cfg, tmp_path / "run")
    first, best = (
        summary["eval_history"][0]["return_mean"],
        max(h["return_mean"] for h in summary["eval_history"]),
    )
    assert first < -900
    assert best > -300
    assert summary["eval"]["return_mean"] > -300
    assert not summary["diverged"]


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["time_limit_s", "train_time_limit_s"])
def test_a_time_limit_stops_the_run_on_its_own_clock(tmp_path, clock):
    """``train.time_limit_s`` bounds the wall time, evaluations included; ``train.train_time_limit_s``
    the training time alone (wall less evaluations), so evaluating after every batch stretches the
    wall time of the second but not where it stops training."""
    limit = 1.5
    cfg = compose_config(
        [
            "experiment=smoke",
            "logger=quiet",
            "train.total_steps=10000000",
            "eval.every=64",
            "eval.episodes=32",
            "checkpoint.every=0",
            f"train.{clock}={limit}",
        ]
    )
    summary = train(cfg, tmp_path / "run")
    assert summary["env_steps"] < 10_000_000 and summary["eval_wall_time_s"] > 0.2
    spent = summary["wall_time_s"] if clock == "time_limit_s" else summary["train_wall_time_s"]
    assert limit <= spent < limit + 0.5
    if clock == "time_limit_s":
        assert summary["train_wall_time_s"] < limit
    else:
        assert summary["wall_time_s"] > limit + 0.2


@pytest.mark.slow
def test_summary_and_run_directory(tmp_path):
    cfg = compose_config(["experiment=smoke", "logger.progress=false"])
    summary = train(cfg, tmp_path / "run")
    assert set(summary) >= SUMMARY_KEYS
    assert set(summary["eval"]) == {"return_mean", "return_std", "episodes"}
    assert summary["eval"]["episodes"] == 4
    assert summary["experiment"] == "smoke" and summary["env"] == "pendulum" and summary["algo"] == "approx_q"
    assert summary["env_steps"] == 2048 and summary["updates"] > 0 and summary["diverged"] is False
    assert summary["train_wall_time_s"] + summary["eval_wall_time_s"] == pytest.approx(
        summary["wall_time_s"], abs=0.01
    )
    assert [h["env_steps"] for h in summary["eval_history"]] == [1024, 2048]
    assert {"env_steps", "wall_time_s", "train_wall_time_s", "return_mean", "return_std"} <= set(
        summary["eval_history"][0]
    )
    run_dir = Path(summary["run_dir"])
    assert json.loads((run_dir / "summary.json").read_text()) == summary
    assert (run_dir / "config.yaml").is_file()
    assert list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    assert [p.name for p in ckpt.list_checkpoints(run_dir / "checkpoints")] == [
        "step_0000001536.pt",
        "step_0000002048.pt",
    ]
    with pytest.raises(ConfigError, match="already holds a run"):
        train(cfg, run_dir)


@pytest.mark.slow
def test_tensorboard_tags(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = compose_config(["experiment=smoke", "logger.progress=false"])
    train(cfg, tmp_path / "run")
    events = EventAccumulator(str(tmp_path / "run" / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    tags = events.Tags()
    for tag in (
        "train/episode_return",
        "eval/return_mean",
        "losses/loss_q",
        "values/td_error",
        "values/q_mean",
        "diagnostics/param_norm",
        "charts/epsilon",
        "charts/env_steps_per_s",
        "charts/updates_per_s",
    ):
        assert tag in tags["scalars"], tag
    assert "surfaces/value_policy" in tags["images"] and "eval/video" in tags["images"]
    assert "eval/trajectory" in tags["images"]  # the state and the action of an evaluation episode
    video = events.Images("eval/video")[-1]
    assert video.width >= 240 and video.height >= 240  # big enough to watch
    assert any(t.startswith("params/") for t in tags["histograms"])
    assert "config/text_summary" in tags["tensors"]


def test_a_grid_covers_the_configured_state_box():
    from rltorch.algorithms.networks import build_q_network

    cfg = compose_config(
        ["approximator=fuzzy", "approximator.state_low=[-3,-20]", "approximator.state_high=[3,20]"]
    )
    env = build_env(cfg.env, seed=0, discrete=True)
    grid = build_q_network(cfg.approximator, env_info(cfg.env, env)).module.features.base
    assert grid.low.tolist() == [-3.0, -20.0] and grid.high.tolist() == [3.0, 20.0]
    default = build_q_network(compose_config(["approximator=fuzzy"]).approximator, env_info(cfg.env, env))
    assert default.module.features.base.high.tolist() == pytest.approx([math.pi, 8.0])


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        ["approximator=rbf", "algo.lr=0.02"],
        ["approximator=fuzzy", "algo.lr=0.02"],
        ["approximator=cmac", "algo.lr=0.02", "algo.target_update=hard", "algo.double_q=true"],
        ["approximator=averaging_mlp", "algo.update=averaging", "algo.trunk=frozen"],
        [
            "approximator=averaging_mlp",
            "approximator.output=normalized_relu",
            "algo.update=averaging",
            "algo.trunk=averaging",
        ],
        ["env=gym_pendulum", "approximator=rbf", "algo.target=expected_sarsa"],
        ["env=maze", "approximator=one_hot", "algo.target=sarsa", "algo.exploration.schedule=glie"],
    ],
)
def test_every_approximator_runs_through_the_same_loop(tmp_path, overrides):
    cfg = compose_config([*QUIET, *overrides, "train.total_steps=512", "eval.every=0"])
    summary = train(cfg, tmp_path / "run")
    assert summary["env_steps"] == 512 and summary["updates"] > 0
    assert not summary["diverged"]
    assert torch.isfinite(torch.tensor(summary["eval"]["return_mean"]))


def test_exploration_schedule_is_checkpointed_state():
    module = EpsilonGreedy(5, EpsilonSchedule("linear", 1.0, 0.1, 100))
    module.step(50)
    assert module.epsilon == pytest.approx(0.55)
    restored = EpsilonGreedy(5, EpsilonSchedule("linear", 1.0, 0.1, 100))
    restored.load_state_dict(module.state_dict())
    assert restored.epsilon == pytest.approx(0.55)
    glie = EpsilonGreedy(5, EpsilonSchedule("glie", 0.5, 0.0, 10))
    glie.step(30)
    assert glie.epsilon == pytest.approx(0.5 / 4)


def test_batched_evaluation_runs_n_episodes_at_once():
    from rltorch.algorithms import build_algorithm
    from rltorch.training.evaluation import evaluate

    cfg = compose_config(["logger=quiet"])
    env = build_env(cfg.env, num_envs=6, seed=3)
    info = env_info(cfg.env, env)
    policy = build_algorithm(cfg, info).eval_policy
    first = evaluate(env, policy, max_steps=info.max_steps, seed=7)
    again = evaluate(env, policy, max_steps=info.max_steps, seed=7)
    assert first.episodes == 6 and (first.lengths == 200).all()
    assert torch.equal(first.returns, again.returns)


# --- bad input ----------------------------------------------------------------------------------


def test_unknown_key_and_wrong_type_fail_at_composition():
    with pytest.raises(ConfigCompositionException) as unknown:
        compose_config(["algo.learning_rate=0.1"])
    assert "algo.learning_rate" in str(unknown.value.__cause__ or unknown.value)
    with pytest.raises(ConfigCompositionException) as wrong_type:
        compose_config(["algo.lr=fast"])
    cause = wrong_type.value.__cause__
    assert isinstance(cause, ValidationError) and cause.full_key == "algo.lr"
    with pytest.raises(ConfigCompositionException) as foreign:
        compose_config(["approximator=rbf", "approximator.hidden=[8]"])
    assert isinstance(foreign.value.__cause__, ConfigAttributeError)
    assert foreign.value.__cause__.full_key == "approximator.hidden"


def test_unknown_group_option_lists_the_available_ones():
    with pytest.raises(Exception, match="Available options in 'env'") as error:
        compose_config(["env=mountain_car"])
    assert "gym_pendulum" in str(error.value)
    with pytest.raises(Exception, match="Available options in 'approximator'"):
        compose_config(["approximator=transformer"])


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "env.name=mountain_car",
            r"env.name='mountain_car' is unknown; available: \[.*'gym_pendulum'.*'pendulum'",
        ),
        (
            "approximator.name=transformer",
            r"approximator.name='transformer' is unknown; available: \[.*'rbf'",
        ),
        ("algo.sampler=prioritized", "PrioritizedSampler needs its compiled extension"),
        ("algo.update=bogus", r"algo.update='bogus' is not one of \['standard', 'averaging'\]"),
        ("algo.frames_per_batch=100", "multiple of env.num_envs"),
    ],
)
def test_bad_values_raise_one_clear_config_error(tmp_path, override, message):
    cfg = compose_config([*QUIET, override])
    with pytest.raises(ConfigError, match=message):
        train(cfg, tmp_path / "run")


def _run_with_checkpoint(tmp_path) -> Path:
    cfg = compose_config([*QUIET, "train.total_steps=512", "eval.every=0", "checkpoint.every=256"])
    run_dir = tmp_path / "run"
    train(cfg, run_dir)
    (run_dir / "summary.json").unlink()
    return run_dir


@pytest.mark.slow
def test_truncated_or_foreign_checkpoint_is_a_clear_error(tmp_path):
    run_dir = _run_with_checkpoint(tmp_path)
    cfg = compose_config([*QUIET, "train.total_steps=1024"])
    latest = ckpt.latest_checkpoint(run_dir / "checkpoints")
    data = latest.read_bytes()
    latest.write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match=f"checkpoint {latest} is unreadable"):
        train(cfg, run_dir, resume=True)
    torch.save({"weights": torch.zeros(3)}, latest)
    with pytest.raises(ConfigError, match="not an rltorch training checkpoint"):
        train(cfg, run_dir, resume=True)
    torch.save({"format": ckpt.FORMAT, "version": ckpt.VERSION, "evil": EpsilonSchedule()}, latest)
    with pytest.raises(ConfigError, match="unreadable: it holds objects other than tensors") as evil:
        train(cfg, run_dir, resume=True)
    assert "weights_only" not in str(evil.value)


# --- the script ---------------------------------------------------------------------------------


def sigkill_after_first_checkpoint(args: list[str], run_dir: Path, *, wait: float = 0.5) -> int:
    """Runs the script with ``args`` into ``run_dir``, SIGKILLs it ``wait`` s after its first
    checkpoint appears, and returns the env step of the newest checkpoint left behind."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    process = script_server.start(SCRIPT, *args, f"hydra.run.dir={run_dir}", cwd=ROOT, env=env)
    try:
        deadline = time.monotonic() + 90
        while not ckpt.list_checkpoints(run_dir / "checkpoints"):
            assert process.poll() is None and time.monotonic() < deadline, "no checkpoint appeared"
            time.sleep(0.1)
        time.sleep(wait)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    latest = ckpt.latest_checkpoint(run_dir / "checkpoints")
    return int(torch.load(latest, weights_only=True)["counters"]["env_steps"])


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize(
    "algo, updates",
    [
        ([], lambda total: ((total - 256) // 64 + 1) * 16),  # 0.25 updates per step from step 256 on
        (
            ["algo=cacla"],
            lambda total: (total - 256) // 64 + 1,
        ),  # one update per batch of 64 from step 256 on
    ],
)
def test_sigkill_mid_run_then_resume_finishes_the_same_run(tmp_path, algo, updates):
    run_dir = tmp_path / "killed"
    killed_at = sigkill_after_first_checkpoint(
        [*QUIET, *algo, "train.total_steps=40000", "checkpoint.every=512"], run_dir
    )
    assert not (run_dir / "summary.json").exists()
    assert killed_at > 0
    total = max(2048, (killed_at // 64 + 16) * 64)

    result = run_script(f"resume={run_dir}", f"train.total_steps={total}")
    assert result.returncode == 0, result.stderr
    assert last_line(result.stdout) == f"run directory: {run_dir}"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["env_steps"] == total and summary["segments"] == 2
    assert summary["updates"] == updates(total)
    steps = [h["env_steps"] for h in summary["eval_history"]]
    assert steps == sorted(set(steps)) and steps[-1] == total
    # the values too: those of a run of the same seed that was never killed
    reference_cfg = compose_config([*QUIET, *algo, f"train.total_steps={total}", "checkpoint.every=512"])
    reference = train(reference_cfg, tmp_path / "reference")
    assert _without_times(summary["eval_history"]) == _without_times(reference["eval_history"])
    assert summary["episodes"] == reference["episodes"]
    assert_same_parameters(summary["final_checkpoint"], reference["final_checkpoint"])


@pytest.mark.slow
def test_divergence_stops_cleanly_with_diverged_true(tmp_path):
    run_dir = tmp_path / "diverged"
    result = run_script(
        *QUIET, "algo.lr=1e8", "algo.optimizer=sgd", "algo.grad_clip=null", f"hydra.run.dir={run_dir}"
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "Traceback" not in output
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["diverged"] is True
    assert f"diverged at env step {summary['diverged_at']['env_steps']}" in output
    assert last_line(result.stdout) == f"run directory: {run_dir}"


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_bad_key_is_one_hydra_error_and_help_lists_groups():
    result = run_script("algo.learning_rate=0.1")
    assert result.returncode != 0
    assert "algo.learning_rate" in result.stderr and "Traceback" not in result.stderr
    helped = run_script("--help")
    assert helped.returncode == 0
    for group in ("env:", "algo:", "approximator:", "logger:", "experiment:"):
        assert group in helped.stdout
    assert "resume=" in helped.stdout


def test_submitit_slurm_launcher_config_composes():
    cfg = compose_config(["hydra/launcher=slurm", "seed=3"], return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert launcher.timeout_min > 0 and launcher.cpus_per_task >= 1
    default = compose_config([], return_hydra_config=True)
    assert "JoblibLauncher" in default.hydra.launcher._target_


@pytest.mark.slow
@pytest.mark.subprocess
def test_joblib_multirun_two_seeds(tmp_path):
    """Two seeds on joblib's workers, each its own run directory; a second multirun pointed at the
    same ``hydra.sweep.dir`` is refused before it writes anything."""
    sweep = tmp_path / "sweep"
    result = run_script(
        "-m",
        "seed=0,1",
        *QUIET,
        "train.total_steps=512",
        "eval.every=0",
        f"hydra.sweep.dir={sweep}",
        timeout=150,
        cold=True,
    )
    assert result.returncode == 0, result.stderr
    summaries = [json.loads(p.read_text()) for p in sorted(sweep.glob("*/summary.json"))]
    assert sorted(s["seed"] for s in summaries) == [0, 1]
    assert all(s["env_steps"] == 512 for s in summaries)
    assert summaries[0]["eval"]["return_mean"] != summaries[1]["eval"]["return_mean"]
    records = {p: p.read_bytes() for p in [sweep / "multirun.yaml", *sweep.glob("*/.hydra/*.yaml")]}
    again = run_script("-m", "seed=5,6", *QUIET, "train.total_steps=512", f"hydra.sweep.dir={sweep}")
    assert again.returncode == 2, again.stderr
    assert last_line(again.stderr) == (
        f"error: hydra.sweep.dir={sweep} already holds a sweep (multirun.yaml); give the multirun a new "
        "hydra.sweep.dir (or continue one of its runs with resume=<its run directory>)"
    )
    assert {p: p.read_bytes() for p in records} == records  # the first sweep's records untouched


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize(
    "args, expected",
    [
        (["--help"], "approximator:"),
        (["--cfg", "job", "algo=cacla", "actor=rbf"], "actor_rule: cacla"),
        (["algo=cacla", "algo.batch_size=3"], "algo.batch_size"),
    ],
)
def test_help_config_and_composition_errors_answer_without_importing_torch(args, expected):
    probe = (
        "import runpy, sys\n"
        f"sys.argv = [{str(SCRIPT)!r}, *{args!r}]\n"
        "try:\n"
        f"    runpy.run_path({str(SCRIPT)!r}, run_name='__main__')\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('TORCH IMPORTED' if 'torch' in sys.modules else 'TORCH NOT IMPORTED', flush=True)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert expected in result.stdout + result.stderr
    assert "TORCH NOT IMPORTED" in result.stdout, result.stdout + result.stderr


# --- resume and checkpoints belong to their run (issue 9, first part) -----------------------------


def _scalar_steps(run_dir: Path) -> dict[str, list[int]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    return {
        tag: [e.step for e in events.Scalars(tag)] for tag in events.Tags()["scalars"] if "episode" not in tag
    }


def _scalar_values(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag's (step, value) list as TensorBoard reads it back, rates per second aside."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    return {
        tag: [(e.step, e.value) for e in events.Scalars(tag)]
        for tag in events.Tags()["scalars"]
        if not tag.endswith("_per_s")
    }


def _without_times(history: list[dict]) -> list[dict]:
    return [{key: value for key, value in entry.items() if "wall_time" not in key} for entry in history]


def assert_same_parameters(path_a, path_b) -> None:
    a = torch.load(path_a, weights_only=True)["algorithm"]["modules"]
    b = torch.load(path_b, weights_only=True)["algorithm"]["modules"]
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


KILL_MOMENTS = [
    ("save", 512),  # right after a checkpoint
    ("learn", 704),  # between checkpoints, after points past the checkpoint were logged
    ("learn", 320),  # before the first checkpoint
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["algo=cacla", "algo.lr_schedule.schedule=cosine", "algo.lr_schedule.end=0.1"],
        ["env=cleaning_robot", "approximator=one_hot", "env.num_envs=8"],
        ["env=cartpole_cascade", "algo=cacla", "approximator=fuzzy", "actor=fuzzy"],
        ["algo=nac", "algo.natural_gradient=episodic", "algo.episodes_per_update=4", "env=lqr"]
        + ["actor=fuzzy", "actor.num_points=[3]", "approximator=fuzzy", "approximator.num_points=[9]"],
        ["algo=nac", "algo.natural_gradient=lstd", "algo.lstd_lambda=0.5", "algo.lstd_forget=0.5", "env=lqr"]
        + ["actor=fuzzy", "actor.num_points=[3]", "approximator=fuzzy", "approximator.num_points=[9]"],
    ],
    ids=["approx_q", "cacla", "cleaning_robot", "cascade", "episodic_nac", "lstd_nac"],
)
def test_a_run_killed_at_any_moment_resumes_to_the_values_of_an_uninterrupted_one(
    tmp_path, monkeypatch, overrides
):
    """Every scalar's (step, value) list, the evaluations and the final parameters of a run killed
    (and resumed) at each of KILL_MOMENTS equal those of the same seed's uninterrupted run: the
    copies, their partial episodes and the loss window come back from the checkpoint."""
    from rltorch.training import trainer

    cfg = compose_config(
        ["experiment=smoke", "logger.progress=false", "logger.video=false", "eval.every=256"]
        + ["logger.scalars_every=128"]
        + [
            "checkpoint.every=256",
            "checkpoint.keep=10",
            "train.total_steps=768",
            "env.max_steps=48",
            *overrides,
        ]
    )
    reference = train(cfg, tmp_path / "reference")
    expected = _scalar_values(tmp_path / "reference")
    assert any(values for tag, values in expected.items() if tag.startswith("train/episode"))
    for moment, kill_step in KILL_MOMENTS:
        method = getattr(trainer.Trainer, moment)

        def die_at(self, *args, method=method, kill_step=kill_step):
            out = method(self, *args)
            if self.counters.env_steps == kill_step:
                raise KeyboardInterrupt  # what SIGKILL does to the loop, without the process boundary
            return out

        killed = tmp_path / f"killed_{moment}_{kill_step}"
        monkeypatch.setattr(trainer.Trainer, moment, die_at)
        with pytest.raises(KeyboardInterrupt):
            train(cfg, killed)
        monkeypatch.setattr(trainer.Trainer, moment, method)
        stale = killed / "checkpoints" / ".step_0000000768.pt.tmp-999999999"  # a kill mid-write leaves it
        stale.parent.mkdir(exist_ok=True)
        stale.write_bytes(b"half a checkpoint")
        summary = train(cfg, killed, resume=True)
        assert not stale.exists()
        assert _scalar_values(killed) == expected, (moment, kill_step)
        assert _without_times(summary["eval_history"]) == _without_times(reference["eval_history"])
        for key in ("env_steps", "updates", "episodes", "eval"):
            assert summary[key] == reference[key], key
        assert_same_parameters(summary["final_checkpoint"], reference["final_checkpoint"])


@pytest.mark.slow
def test_resume_after_the_final_checkpoint_adds_nothing(tmp_path):
    cfg = compose_config(["experiment=smoke", "logger.progress=false", "train.total_steps=1024"])
    first = train(cfg, tmp_path / "run")
    (tmp_path / "run" / "summary.json").unlink()  # killed after the final checkpoint, before the summary
    config_mtime = (tmp_path / "run" / "config.yaml").stat().st_mtime_ns
    again = train(cfg, tmp_path / "run", resume=True)
    for key in ("env_steps", "updates", "episodes", "eval", "eval_history"):
        assert again[key] == first[key], key
    assert (tmp_path / "run" / "config.yaml").stat().st_mtime_ns == config_mtime  # unchanged: not rewritten
    steps = _scalar_steps(tmp_path / "run")
    for tag, seen in steps.items():
        assert seen == sorted(set(seen)), (tag, seen)  # no step written twice, not even the final one
    assert steps["eval/return_mean"] == [1024]


@pytest.mark.slow
@pytest.mark.parametrize(
    "override, key",
    [
        ("algo.optimizer=sgd", "algo.optimizer"),
        ("algo.buffer_size=4096", "algo.buffer_size"),
        ("algo.target=sarsa", "algo.target"),
        ("approximator.hidden=[32,32]", "approximator.hidden"),
        ("env.num_actions=3", "env.num_actions"),
    ],
)
def test_a_checkpoint_is_refused_by_a_run_with_another_config(tmp_path, override, key):
    run_dir = _run_with_checkpoint(tmp_path)
    other = compose_config([*QUIET, "train.total_steps=1024", override])
    with pytest.raises(
        ConfigError, match=rf"belongs to another run: it was written with {key}=.*this run has {key}="
    ):
        train(other, run_dir, resume=True)


def test_a_checkpoint_with_only_format_tags_is_a_clear_error(tmp_path):
    run_dir = _run_with_checkpoint(tmp_path)
    latest = ckpt.latest_checkpoint(run_dir / "checkpoints")
    torch.save({"format": ckpt.FORMAT, "version": ckpt.VERSION}, latest)
    with pytest.raises(ConfigError, match="not a complete rltorch training checkpoint"):
        train(compose_config([*QUIET, "train.total_steps=1024"]), run_dir, resume=True)


# --- bad input: one clear error naming the key, nothing left behind (issue 9, fifth part) ---------

BAD_INPUTS = [
    ("env.num_envs=0", "env.num_envs"),
    ("env.max_steps=0", "env.max_steps"),
    ("env.num_actions=1", "env.num_actions"),
    ("env.name=mountain_car", "env.name"),
    ("approximator.init_std=-1", "approximator.init_std"),
    ("approximator.init=uniform approximator.init_low=5 approximator.init_high=1", "approximator.init_low"),
    ("approximator.hidden=[64,0]", "approximator.hidden"),
    ("approximator=rbf approximator.width=0", "approximator.width"),
    ("approximator=rbf approximator.num_centers=[0,5]", "approximator.num_centers"),
    ("approximator=fuzzy approximator.num_points=[1,5]", "approximator.num_points"),
    ("approximator=cmac approximator.tilings=0", "approximator.tilings"),
    ("approximator=fuzzy approximator.state_low=[-3,-20,0]", "approximator.state_low"),
    ("approximator=fuzzy approximator.state_low=[0,30]", "approximator.state_low"),
    ("approximator=rbf approximator.state_high=[3,inf]", "approximator.state_high"),
    ("approximator=averaging_mlp approximator.temperature=0", "approximator.temperature"),
    ("train.device=cuda", "train.device"),
    ("train.device=banana", "train.device"),
    ("train.num_threads=0", "train.num_threads"),
    ("algo=nac train.precision=bf16", "train.precision"),
    ("train.total_steps=0", "train.total_steps"),
    ("train.stop_return=nan", "train.stop_return"),
    ("seed=-1", "seed"),
    ("algo.lr=inf", "algo.lr"),
    ("algo.lr=0", "algo.lr"),
    ("algo.head_lr=-1", "algo.head_lr"),
    ("algo.grad_clip=-1", "algo.grad_clip"),
    ("algo.grad_clip=nan", "algo.grad_clip"),
    ("algo.reward_scale=nan", "algo.reward_scale"),
    ("algo.reward_scale=0", "algo.reward_scale"),
    ("algo.gamma=1.5", "algo.gamma"),
    ("algo.tau=0", "algo.tau"),
    ("algo.batch_size=0", "algo.batch_size"),
    ("algo.buffer_size=0", "algo.buffer_size"),
    ("algo.updates_per_step=-1", "algo.updates_per_step"),
    ("algo.updates_per_step=inf", "algo.updates_per_step"),
    ("algo.learning_starts=-5", "algo.learning_starts"),
    ("algo.target_period=0", "algo.target_period"),
    ("algo.frames_per_batch=100", "algo.frames_per_batch"),
    ("algo.exploration.start=2", "algo.exploration.start"),
    ("algo.exploration.steps=0", "algo.exploration.steps"),
    ("algo.update=bogus", "algo.update"),
    ("checkpoint.keep=0", "checkpoint.keep"),
    ("checkpoint.every=-1", "checkpoint.every"),
    ("eval.episodes=0", "eval.episodes"),
    ("eval.every=-1", "eval.every"),
    ("logger.scalars_every=-1", "logger.scalars_every"),
    ("algo=cacla algo.lmbda=2", "algo.lmbda"),
    ("algo=cacla algo.var_beta=-0.1", "algo.var_beta"),
    ("algo=cacla algo.var_init=0", "algo.var_init"),
    ("algo=cacla_var algo.max_repeats=0", "algo.max_repeats"),
    ("algo=cacla algo.actor_lr=nan", "algo.actor_lr"),
    ("algo=actor_critic_replay algo.policy_delay=0", "algo.policy_delay"),
    ("algo=actor_critic_replay algo.policy_noise=-0.1", "algo.policy_noise"),
    ("algo=actor_critic_replay algo.tau=1.5", "algo.tau"),
]


@pytest.mark.parametrize("overrides, key", BAD_INPUTS)
def test_bad_input_is_one_config_error_naming_the_key_and_leaves_no_run_directory(tmp_path, overrides, key):
    cfg = compose_config([*QUIET, *overrides.split()])
    with pytest.raises(ConfigError) as error:
        train(cfg, tmp_path / "run")
    message = str(error.value)
    assert key in message and "\n" not in message, message
    assert not (tmp_path / "run").exists()


def test_every_numeric_key_of_every_schema_has_a_value_rule():
    """Every int / float key of every schema (nested ones included) declares its range on its field,
    every str key its choices or free text; a key added without one fails here."""
    from rltorch.settings import field_rule, numeric_fields, text_fields
    from rltorch.training import config

    schemas = config.schema_tree()
    names = {schema.__name__ for schema in schemas}
    assert {"SigmaConfig", "HERConfig", "ExplorationConfig", "CollectorConfig", "ApproxQConfig"} <= names
    missing = sorted(
        f"{schema.__name__}.{name}"
        for schema in schemas
        for name in numeric_fields(schema)
        if (rule := field_rule(schema, name)) is None or rule.range is None
    )
    assert not missing, f"declare a range with rltorch.settings.setting() for {missing}"
    unruled = sorted(
        f"{schema.__name__}.{name}"
        for schema in schemas
        for name in text_fields(schema)
        if (rule := field_rule(schema, name)) is None or (rule.choices is None and not rule.free_text)
    )
    assert not unruled, f"declare the choices (rltorch.choices) or free_text of {unruled}"
    text = {name for schema in schemas for name in text_fields(schema)}
    assert {"loss", "actor_rule", "strategy", "schedule", "optimizer"} <= text


def test_the_checkpoint_fingerprint_is_the_schema_state_keys():
    """The keys that shape saved state are marked on their fields; the fingerprint records exactly
    those of the run's algorithm (plus every env / approximator / actor key)."""
    from rltorch.algorithms.schemas import ALGORITHMS
    from rltorch.settings import state_keys
    from rltorch.training.state import fingerprint

    assert "her.enabled" in state_keys(ALGORITHMS["approx_q"].schema)
    assert "lr" not in state_keys(ALGORITHMS["approx_q"].schema)
    assert state_keys(ALGORITHMS["fuzzy_q_iteration"].schema) == ["reward_scale", "substeps", "dtype"]
    cfg = compose_config(["algo=actor_critic_replay", "actor=mlp"])
    keys = {key.removeprefix("algo.") for key in fingerprint(cfg) if key.startswith("algo.")}
    assert keys == {"name", *state_keys(ALGORITHMS["actor_critic_replay"].schema)}


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo=actor_critic_replay algo.loss=sac", r"algo.loss='sac' is not one of \['ddpg', 'td3'\]"),
        ("algo=cacla algo.actor_rule=ppo", r"algo.actor_rule='ppo' is not one of"),
        ("algo.exploration.schedule=cosine", r"algo.exploration.schedule='cosine' is not one of"),
        ("algo.optimizer=rmsprop", r"algo.optimizer='rmsprop' is not one of \['adam', 'sgd'\]"),
        ("train.precision=fp16", r"train.precision='fp16' is not one of \['fp32', 'bf16'\]"),
        ("approximator.activation=gelu", r"approximator.activation='gelu' is not one of"),
        ("experiment=fetch_reach algo.her.strategy=later", r"algo.her.strategy='later' is not one of"),
    ],
)
def test_a_bad_choice_is_refused_before_anything_is_built(tmp_path, override, message):
    cfg = compose_config(["logger=quiet", *override.split()])
    with pytest.raises(ConfigError, match=message):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_resume_of_a_missing_or_foreign_directory_is_refused(tmp_path):
    cfg = compose_config(QUIET)
    with pytest.raises(ConfigError, match="holds no rltorch run"):
        train(cfg, tmp_path / "missing", resume=True)
    assert not (tmp_path / "missing").exists()
    (tmp_path / "other").mkdir()
    with pytest.raises(ConfigError, match="holds no rltorch run"):
        train(cfg, tmp_path / "other", resume=True)


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("override", ["env.num_envs=0", "algo.lr=inf", "train.device=banana"])
def test_cli_bad_value_is_one_line_and_a_nonzero_exit(tmp_path, override):
    result = run_script(*QUIET, override, f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    error_lines = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(error_lines) == 1 and override.split("=")[0] in error_lines[0]
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
@pytest.mark.subprocess
def test_one_writer_per_run_directory_and_a_dead_writers_lock_is_taken_over(tmp_path):
    run_dir = tmp_path / "busy"
    args = [*QUIET, "train.total_steps=400000", "checkpoint.every=512", f"hydra.run.dir={run_dir}"]
    process = script_server.start(SCRIPT, *args, cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while not ckpt.list_checkpoints(run_dir / "checkpoints"):
            assert process.poll() is None and time.monotonic() < deadline, "no checkpoint appeared"
            time.sleep(0.2)
        cfg = compose_config([*QUIET, "train.total_steps=400000"])
        with pytest.raises(ConfigError, match=rf"in use by another run \(pid {process.pid}\)"):
            train(cfg, run_dir, resume=True)
        with pytest.raises(ConfigError, match="already holds a run"):
            train(cfg, run_dir)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    killed_at = int(
        torch.load(ckpt.latest_checkpoint(run_dir / "checkpoints"), weights_only=True)["counters"][
            "env_steps"
        ]
    )
    longer = compose_config([*QUIET, f"train.total_steps={killed_at + 512}"])
    summary = train(longer, run_dir, resume=True)
    assert summary["env_steps"] == killed_at + 512


@pytest.mark.parametrize("period", [1, 3])
def test_a_hard_target_is_copied_every_target_period_updates(period):
    from rltorch.algorithms.approx_q import build_loss, build_target_updater

    cfg = compose_config(["algo.target_update=hard", f"algo.target_period={period}"])
    env = build_env(cfg.env, seed=0, discrete=True)
    from rltorch.algorithms.networks import build_q_network

    loss = build_loss(cfg.algo, build_q_network(cfg.approximator, env_info(cfg.env, env)))
    updater = build_target_updater(cfg.algo, loss)
    online = loss.value_network_params.flatten_keys()
    target = loss.target_value_network_params.flatten_keys()
    key = next(iter(online.keys()))
    copied = []
    for _ in range(3 * period):
        with torch.no_grad():
            online[key].add_(1.0)
        updater.step()
        copied.append(bool(torch.equal(target[key], online[key])))
    assert copied == [(update % period == 0) for update in range(1, 3 * period + 1)]


DEMOS = {
    "cartpole_cascade": ["env.num_envs=16", "env.max_steps=100", "algo.frames_per_batch=128"],
    "dc_motor_actor_critic": [
        "env.num_envs=16",
        "env.max_steps=200",
        "algo.frames_per_batch=128",
        "eval.max_steps=200",
        "eval.success_from=100",
    ],
}


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("experiment", sorted(DEMOS))
def test_the_lecture_demos_resume_after_sigkill_to_an_uninterrupted_runs_values(tmp_path, experiment):
    """Deck 000's demos as Hydra experiments: killed with SIGKILL after a checkpoint and resumed,
    every scalar, evaluation and parameter equals that of the same seed's uninterrupted run, and
    the run directory holds the surfaces and a trajectory in TensorBoard."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    common = [f"experiment={experiment}", "logger.progress=false", "logger.video=false", *DEMOS[experiment]]
    common += ["eval.every=512", "eval.episodes=2", "checkpoint.every=512"]
    run_dir = tmp_path / "killed"
    killed_at = sigkill_after_first_checkpoint([*common, "train.total_steps=400000"], run_dir, wait=0.3)
    total = killed_at + 1024
    result = run_script(f"resume={run_dir}", f"train.total_steps={total}", timeout=240)
    assert result.returncode == 0, result.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    reference = train(compose_config([*common, f"train.total_steps={total}"]), tmp_path / "reference")
    assert summary["env_steps"] == total and summary["segments"] == 2
    assert _without_times(summary["eval_history"]) == _without_times(reference["eval_history"])
    assert_same_parameters(summary["final_checkpoint"], reference["final_checkpoint"])
    if reference["best"] is not None:  # eval.keep_best: the kept policy is the uninterrupted run's too
        assert summary["best"]["env_steps"] == reference["best"]["env_steps"]
        assert_same_parameters(summary["best"]["checkpoint"], reference["best"]["checkpoint"])
    assert _scalar_values(run_dir) == _scalar_values(tmp_path / "reference")
    events = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    assert {"surfaces/value_policy", "eval/trajectory"} <= set(events.Tags()["images"])


@pytest.mark.slow
def test_judge_scores_the_policy_on_starts_its_stopping_rule_never_saw(tmp_path):
    """rltorch-judge's judge_run: the newest checkpoint's greedy policy on a fresh env seeded 50,000,
    equal to an independent evaluation of load_run's policy on such an env; the eval seed is refused."""
    from rltorch.envs.build import build_env
    from rltorch.training.evaluation import evaluate
    from rltorch.training.judge import judge_run
    from rltorch.training.state import load_run

    cfg = compose_config([*QUIET, "train.total_steps=512", "eval.episodes=4"])
    summary = train(cfg, tmp_path / "run")
    judged = judge_run(tmp_path / "run", episodes=8)
    assert judged["episodes"] == 8 and judged["seed"] == 50_000 and judged["success_rate"] is None
    _, parts = load_run(tmp_path / "run")
    env = build_env(cfg.env, num_envs=8, seed=50_000, discrete=True)
    expected = evaluate(env, parts.algorithm.eval_policy, max_steps=parts.info.max_steps, seed=50_000)
    assert judged["return_mean"] == pytest.approx(expected.return_mean, abs=1e-4)
    assert judged["return_mean"] != pytest.approx(summary["eval"]["return_mean"], abs=1e-6)  # other starts
    with pytest.raises(ConfigError, match="eval.seed"):
        judge_run(tmp_path / "run", seed=int(cfg.eval.seed))


def test_parts_close_both_envs_once():
    from rltorch.training.parts import build_parts

    parts = build_parts(compose_config(["experiment=smoke", "logger=quiet"]), env_seed=0)
    parts.env.reset()
    parts.close()
    assert parts.env.is_closed and parts.eval_env.is_closed
    parts.close()
