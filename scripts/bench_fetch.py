"""Benchmark: FetchReach-v4 with hindsight replay against Stable-Baselines3, and Fetch throughput.

    python scripts/bench_fetch.py [--seeds 0 1 2] [--learners ddpg_her sac_her q_her sb3_sac] [--throughput]

Every learner runs in its own process, one after another, single-threaded. Each is evaluated
every 500 env steps on 20 deterministic episodes (fixed goals) and stops at the first evaluation
with success rate >= 0.95 (the stopping rule), or at 5,000 env steps (rltorch's Q-learning:
10,000). Reported per run: env steps and seconds until then (``startup``: process start to the
first env step; ``train``: from the first env step, evaluation time excluded; ``whole`` = both),
and ``judged``: the stopped policy's success rate on 20 goals that neither training nor the
stopping rule saw (gymnasium resets with seeds 50,000-50,019, success = ``is_success`` at step 50).

Learners: ``ddpg_her`` = ``experiment=fetch_reach`` (the replay actor-critic, DDPG + HER with the
HER baselines' schedule, 2 x 64 networks), ``ddpg_her_large`` the same with the baselines' 3 x 256,
``sac_her`` = ``experiment=fetch_reach_sac`` (rltorch's soft actor-critic + HER, the same schedule and
networks), ``q_her`` = ``experiment=fetch_reach_q`` (approximate Q-learning, 81 discrete actions, HER),
``q_her_averaging`` = ``experiment=fetch_reach_averaging`` (the same with deck 001's averaging rule on the
prototype network), ``ddpg_her_averaging`` = ``experiment=fetch_reach_ddpg_averaging`` (``ddpg_her`` with
that averaging network as the critic),
``sb3_sac`` = SB3 SAC + HerReplayBuffer with rl-zoo's FetchReach settings (future, 4 goals, batch
256, gamma 0.95, lr 1e-3, learning_starts 1000, [64, 64], one critic, VecNormalize observations;
rl-zoo's TimeFeatureWrapper from sb3-contrib is left out, as in the earlier tables). SB3 needs the ``bench``
extra. ``--push [--override KEY=VALUE ...] [--clock wall|training]`` trains ``experiment=fetch_push`` for
``--minutes`` (60) of wall time (or of training alone) per seed and prints its success curve, the env steps and minutes at eval success 0.5 / 0.8 / 0.9 and the
final policy's success on ``--goals`` (100) unseen goals; ``--judge RUN_DIR ... [--goals N] [--best]``
judges trained Fetch runs on N unseen goals (reset seeds 50,000 on); ``--push-peers [rltorch sb3_sac
sb3_tqc] --minutes M --goals N`` trains FetchPush-v4 for M training minutes per run with each peer
(rl-zoo's FetchPush settings for SB3 SAC and sb3-contrib TQC, both with HER) and prints success
against minutes and the judged success on N unseen goals. ``--her-sampling`` times a HER sample at
300,000 stored transitions in TorchRL's buffer and the project's. ``--throughput`` prints env steps/s (raw gymnasium, the TorchRL env in one process and in
worker processes, through the training collector) and updates/s at batch 256.
"""

from __future__ import annotations

import time

PROCESS_START = time.time()

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scripts.worker import fmt, run_worker  # noqa: E402

THRESHOLD = 0.95
EVAL_EVERY = 500
EVAL_EPISODES = 20
JUDGE_SEEDS = range(50_000, 50_020)
ENV_ID = "FetchReach-v4"
LARGE = ["approximator.hidden=[256,256,256]", "actor.hidden=[256,256,256]"]
PRESETS = {
    "ddpg_her": ["experiment=fetch_reach"],
    "ddpg_her_large": ["experiment=fetch_reach", *LARGE],
    "q_her": ["experiment=fetch_reach_q"],
    "q_her_averaging": ["experiment=fetch_reach_averaging"],
    "ddpg_her_averaging": ["experiment=fetch_reach_ddpg_averaging"],
    "sac_her": ["experiment=fetch_reach_sac"],
}
CAPS = {
    "ddpg_her": 5_000,
    "ddpg_her_large": 5_000,
    "q_her": 10_000,
    "q_her_averaging": 10_000,
    "ddpg_her_averaging": 5_000,
    "sac_her": 5_000,
    "sb3_sac": 5_000,
}
NAMES = {
    "ddpg_her": "rltorch DDPG + HER, 2 x 64 (experiment=fetch_reach)",
    "ddpg_her_large": "rltorch DDPG + HER, 3 x 256 (experiment=fetch_reach, the baselines' size)",
    "q_her": "rltorch approximate Q + HER, 81 actions (experiment=fetch_reach_q)",
    "q_her_averaging": "rltorch averaging Q + HER, prototype network (experiment=fetch_reach_averaging)",
    "ddpg_her_averaging": "rltorch DDPG + HER, averaging prototype critic (experiment=fetch_reach_ddpg_averaging)",
    "sac_her": "rltorch SAC + HER, 2 x 64 (experiment=fetch_reach_sac)",
    "sb3_sac": "SB3 SAC + HerReplayBuffer (rl-zoo FetchReach settings)",
}


def judge(act, env_id: str = ENV_ID, seeds=JUDGE_SEEDS) -> float:
    """Success rate of ``act(obs_dict) -> action`` over unseen goals (reset seeds ``seeds``) of a Fetch task."""
    import gymnasium as gym
    import gymnasium_robotics  # noqa: F401
    import numpy as np

    env = gym.make(env_id)
    successes = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        done, info = False, {}
        while not done:
            obs, _, terminated, truncated, info = env.step(np.asarray(act(obs), dtype=np.float32).reshape(4))
            done = terminated or truncated
        successes.append(float(info["is_success"]))
    env.close()
    return float(np.mean(successes))


def rltorch_actor(parts):
    """``act(obs_dict) -> action`` of a trained run's deterministic policy."""
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    policy, grid = parts.algorithm.eval_policy, parts.info.action_values

    def act(obs):
        data = TensorDict(
            {
                key: torch.as_tensor(obs[key], dtype=torch.float32).unsqueeze(0)
                for key in ("observation", "desired_goal")
            },
            batch_size=[1],
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = policy(data).get("action")[0]
        return (action if grid is None else grid[int(action)]).numpy()

    return act


PUSH_MARKS = (0.5, 0.8, 0.9)


def first_reach(history: list[dict], mark: float) -> dict | None:
    """The first evaluation of ``history`` with success >= ``mark``, or None."""
    return next((entry for entry in history if entry["success_rate"] >= mark), None)


def push(
    seed: int,
    minutes: float,
    out: Path,
    task: str = "fetch_push",
    goals: int = 100,
    overrides=(),
    clock: str = "wall",
) -> dict:
    """``experiment=fetch_push`` (plus ``overrides``) on ``task`` for a budget of ``minutes`` of wall
    time (``clock="wall"``: ``train.time_limit_s``, evaluations included) or of training
    (``"training"``: ``train.train_time_limit_s``), stopped at eval success >= 0.95: the success curve,
    the env steps and training minutes at which the evaluation first reached 0.5 / 0.8 / 0.9, and the
    stopped policy on ``goals`` unseen goals."""
    import torch

    from rltorch.envs.fetch import fetch_env_id
    from rltorch.training import compose_config, load_run, train

    torch.set_num_threads(1)
    cfg = compose_config(
        [
            "experiment=fetch_push",
            f"env={task}",
            f"seed={seed}",
            f"train.{'train_time_limit_s' if clock == 'training' else 'time_limit_s'}={minutes * 60}",
            f"train.stop_success_rate={THRESHOLD}",
            "logger.progress=false",
            *overrides,
        ]
    )
    summary = train(cfg, out)
    _, parts = load_run(out)
    env_id = fetch_env_id(task)
    judged = judge(rltorch_actor(parts), env_id, range(50_000, 50_000 + goals))
    parts.close()
    print(f"\n{env_id} seed {seed}, collector.backend={cfg.collector.backend}, run directory {out}")
    print(
        f"| env steps | minutes (training) | eval success ({cfg.eval.episodes} fixed goals) | eval return |\n"
        "|---:|---:|---:|---:|"
    )
    history = summary["eval_history"]
    for entry in history:
        print(
            f"| {entry['env_steps']:,} | {entry['train_wall_time_s'] / 60:.1f} | {entry['success_rate']:.2f} | "
            f"{entry['return_mean']:.1f} |"
        )
    print(
        f"final: {summary['env_steps']:,} env steps, {summary['updates']:,} updates, "
        f"{summary['train_wall_time_s'] / 60:.1f} min training + {summary['eval_wall_time_s'] / 60:.1f} min evaluation; "
        f"judged on {goals} unseen goals: success {judged:.3f} (goal >= 0.9)",
        flush=True,
    )
    return {
        "seed": seed,
        "marks": {mark: first_reach(history, mark) for mark in PUSH_MARKS},
        "env_steps": summary["env_steps"],
        "train_min": summary["train_wall_time_s"] / 60,
        "judged": judged,
    }


def push_table(rows: list[dict], goals: int) -> None:
    """One line per seed: eval success's first 0.5 / 0.8 / 0.9 (env steps, training minutes), where it
    stopped and the stopped policy on ``goals`` unseen goals. ``--minutes`` bounds the run's wall
    time, evaluations included."""

    def mark(entry):
        if entry is None:
            return "never"
        return f"{entry['env_steps']:,} ({entry['train_wall_time_s'] / 60:.1f})"

    marks = " | ".join(f"eval {m} (env steps, min)" for m in PUSH_MARKS)
    print(f"\n| seed | {marks} | stopped at (env steps, training min) | judged, {goals} unseen goals |")
    print("|---:|" + "---|" * len(PUSH_MARKS) + "---|---:|")
    for row in rows:
        cells = " | ".join(mark(row["marks"][m]) for m in PUSH_MARKS)
        print(
            f"| {row['seed']} | {cells} | {row['env_steps']:,} ({row['train_min']:.1f}) | {row['judged']:.3f} |"
        )
    passed = sum(row["judged"] >= 0.9 for row in rows)
    print(f"judged >= 0.9 on {goals} unseen goals in {passed} of {len(rows)} seeds", flush=True)


def judge_runs(run_dirs: list[Path], goals: int, best: bool) -> None:
    """Trained runs' deterministic policies on ``goals`` unseen goals (reset seeds 50,000 on), each."""
    import torch

    from rltorch.envs.fetch import fetch_env_id
    from rltorch.training import load_run

    torch.set_num_threads(1)
    print(
        f"| run | policy | env | success on {goals} unseen goals (reset seeds 50,000-{50_000 + goals - 1:,}) |"
    )
    print("|---|---|---|---:|")
    for run_dir in run_dirs:
        cfg, parts = load_run(run_dir, best=best)
        env_id = fetch_env_id(cfg.env.name)
        rate = judge(rltorch_actor(parts), env_id, range(50_000, 50_000 + goals))
        parts.close()
        print(
            f"| {run_dir} | {'best.pt' if best else 'newest checkpoint'} | {env_id} | {rate:.3f} |",
            flush=True,
        )


def cfg_gamma(learner: str) -> float | None:
    """gamma of an averaging preset (its head's bound is r_max / (1 - gamma), r_max = 1 on Fetch), else None."""
    from rltorch.training import compose_config

    cfg = compose_config([*PRESETS[learner], "logger=quiet"])
    return float(cfg.algo.gamma) if cfg.algo.get("update") == "averaging" else None


def worker_rltorch(learner: str, seed: int, max_steps: int, out: Path) -> dict:
    import torch

    from rltorch.training import compose_config, load_run, train

    torch.set_num_threads(1)
    cfg = compose_config(
        PRESETS[learner]
        + [
            f"seed={seed}",
            f"train.total_steps={max_steps}",
            f"train.stop_success_rate={THRESHOLD}",
            f"eval.every={EVAL_EVERY}",
            f"eval.episodes={EVAL_EPISODES}",
            "logger=quiet",
            f"checkpoint.every={max_steps}",
        ]
    )
    summary = train(cfg, out)
    finished = time.time()
    _, parts = load_run(out)
    act = rltorch_actor(parts)
    judged = judge(act)
    parts.close()
    heads = [
        p
        for name, p in parts.algorithm.loss.named_parameters()
        if name.endswith("theta") and "actor" not in name.split(".")[0]
    ]
    startup = finished - PROCESS_START - summary["wall_time_s"]
    hit = next((h for h in summary["eval_history"] if h["success_rate"] >= THRESHOLD), None)
    return {
        "steps_to": hit and hit["env_steps"],
        "startup_s": startup,
        "train_s": hit and hit["train_wall_time_s"],
        "final_steps": summary["env_steps"],
        "final_success": summary["eval"]["success_rate"],
        "judged": judged,
        "head_max_abs": max(float(p.detach().abs().max()) for p in heads) if heads else None,
    }


def worker_sb3(seed: int, max_steps: int) -> dict:
    import gymnasium as gym
    import gymnasium_robotics  # noqa: F401
    import numpy as np
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    env = VecNormalize(DummyVecEnv([lambda: gym.make(ENV_ID)]), norm_obs=True, norm_reward=False)
    env.seed(seed)
    eval_env = gym.make(ENV_ID)

    def act(obs):
        normalized = env.normalize_obs({key: value[None] for key, value in obs.items()})
        return model.predict(normalized, deterministic=True)[0][0]

    def evaluate() -> float:
        successes = []
        for episode in range(EVAL_EPISODES):
            obs, _ = eval_env.reset(seed=10_000 + episode)
            done, info = False, {}
            while not done:
                obs, _, terminated, truncated, info = eval_env.step(act(obs))
                done = terminated or truncated
            successes.append(float(info["is_success"]))
        return float(np.mean(successes))

    class EvalAndStop(BaseCallback):
        def __init__(self):
            super().__init__()
            self.history, self.eval_seconds = [], 0.0

        def _on_training_start(self) -> None:
            self.started = time.perf_counter()
            self.startup = time.time() - PROCESS_START

        def _on_step(self) -> bool:
            if self.num_timesteps % EVAL_EVERY:
                return True
            began = time.perf_counter()
            value = evaluate()
            self.eval_seconds += time.perf_counter() - began
            train_seconds = time.perf_counter() - self.started - self.eval_seconds
            self.history.append(
                {"env_steps": self.num_timesteps, "success_rate": value, "train_s": train_seconds}
            )
            return value < THRESHOLD

    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"goal_selection_strategy": "future", "n_sampled_goal": 4},
        buffer_size=1_000_000,
        batch_size=256,
        gamma=0.95,
        learning_rate=1e-3,
        learning_starts=1000,
        ent_coef="auto",
        policy_kwargs={"net_arch": [64, 64], "n_critics": 1},
        seed=seed,
        verbose=0,
    )
    callback = EvalAndStop()
    model.learn(total_timesteps=max_steps, callback=callback)
    hit = next((h for h in callback.history if h["success_rate"] >= THRESHOLD), None)
    return {
        "steps_to": hit and hit["env_steps"],
        "startup_s": callback.startup,
        "train_s": hit and hit["train_s"],
        "final_steps": callback.history[-1]["env_steps"],
        "final_success": callback.history[-1]["success_rate"],
        "judged": judge(act),
    }


PUSH_PEERS = {
    "rltorch": "rltorch DDPG + HER, 3 x 256, batch 512 (experiment=fetch_push)",
    "sb3_sac": "SB3 SAC + HerReplayBuffer (rl-zoo FetchPush settings)",
    "sb3_tqc": "sb3-contrib TQC + HerReplayBuffer (rl-zoo FetchPush settings)",
}
PUSH_EVAL_MINUTES = 2.0  # the SB3 peers' evaluation period in training minutes (rltorch: eval.every)


def push_peer_rltorch(seed: int, minutes: float, out: Path) -> dict:
    """``experiment=fetch_push`` for ``minutes`` of training (its own evaluation: 20 fixed goals
    every 10,000 env steps, stop at 0.95)."""
    import torch

    from rltorch.training import compose_config, load_run, train

    torch.set_num_threads(1)
    cfg = compose_config(
        [
            "experiment=fetch_push",
            f"seed={seed}",
            f"train.time_limit_s={minutes * 60}",
            f"train.stop_success_rate={THRESHOLD}",
            "logger=quiet",
        ]
    )
    summary = train(cfg, out)
    _, parts = load_run(out)
    parts.close()
    curve = [
        (h["env_steps"], h["train_wall_time_s"] / 60, h["success_rate"]) for h in summary["eval_history"]
    ]
    return {
        "curve": curve,
        "env_steps": summary["env_steps"],
        "updates": summary["updates"],
        "act": rltorch_actor(parts),
    }


def push_peer_sb3(learner: str, seed: int, minutes: float) -> dict:
    """SB3 SAC or sb3-contrib TQC with HER and rl-zoo's FetchPush hyperparameters (hyperparams/tqc.yml:
    batch 2048, gamma 0.95, lr 1e-3, tau 0.05, 3 x 512, two critics, future / 4 goals, 1M buffer;
    one gradient step per env step) for ``minutes`` of training, evaluated on 20 fixed goals every
    ``PUSH_EVAL_MINUTES`` training minutes."""
    import gymnasium as gym
    import gymnasium_robotics  # noqa: F401
    import numpy as np
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    if learner == "sb3_tqc":
        from sb3_contrib import TQC as Model
    else:
        Model = SAC
    env_id = "FetchPush-v4"
    eval_env = gym.make(env_id)
    model = Model(
        "MultiInputPolicy",
        gym.make(env_id),
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"goal_selection_strategy": "future", "n_sampled_goal": 4},
        buffer_size=1_000_000,
        batch_size=2048,
        gamma=0.95,
        learning_rate=1e-3,
        tau=0.05,
        policy_kwargs={"net_arch": [512, 512, 512], "n_critics": 2},
        seed=seed,
        verbose=0,
    )

    def act(obs):
        return model.predict({key: value[None] for key, value in obs.items()}, deterministic=True)[0][0]

    def evaluate() -> float:
        successes = []
        for episode in range(EVAL_EPISODES):
            obs, _ = eval_env.reset(seed=10_000 + episode)
            done, info = False, {}
            while not done:
                obs, _, terminated, truncated, info = eval_env.step(act(obs))
                done = terminated or truncated
            successes.append(float(info["is_success"]))
        return float(np.mean(successes))

    class EvalOnTheClock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.curve, self.eval_seconds, self.next_eval = [], 0.0, PUSH_EVAL_MINUTES

        def _on_training_start(self) -> None:
            self.started = time.perf_counter()

        def _on_step(self) -> bool:
            trained = (time.perf_counter() - self.started - self.eval_seconds) / 60
            if trained < self.next_eval and trained < minutes:
                return True
            began = time.perf_counter()
            self.curve.append((self.num_timesteps, trained, evaluate()))
            self.eval_seconds += time.perf_counter() - began
            self.next_eval += PUSH_EVAL_MINUTES
            return trained < minutes and self.curve[-1][2] < THRESHOLD

    callback = EvalOnTheClock()
    model.learn(total_timesteps=10_000_000, callback=callback)
    return {
        "curve": callback.curve,
        "env_steps": model.num_timesteps,
        "updates": model._n_updates,
        "act": act,
    }


def worker_push_peer(learner: str, seed: int, minutes: float, goals: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        if learner == "rltorch":
            result = push_peer_rltorch(seed, minutes, Path(tmp) / "run")
        else:
            result = push_peer_sb3(learner, seed, minutes)
        act = result.pop("act")
        result["judged"] = judge(act, "FetchPush-v4", range(50_000, 50_000 + goals))
    return result


def push_peers(learners: list[str], seeds: list[int], minutes: float, goals: int) -> None:
    """Each peer in its own process, one after another, for the same training-minute budget."""
    marks = [m for m in (5, 10, 15, 20, 30, 45, 60) if m <= minutes] or [minutes]
    print(
        f"FetchPush-v4, {minutes:g} training minutes per run, one thread per process, one run at a time; "
        f"success on 20 fixed goals at the last evaluation before each mark; judged: the final policy on "
        f"{goals} unseen goals (reset seeds 50,000-{50_000 + goals - 1:,})\n",
        flush=True,
    )
    header = " | ".join(f"{m:g} min" for m in marks)
    rows = []
    for seed in seeds:
        for learner in learners:
            extra = ("--minutes", str(minutes), "--goals", str(goals))
            result = run_worker(__file__, f"push:{learner}", seed, 0, extra)
            print(json.dumps({"learner": learner, "seed": seed, **result}), flush=True)
            rows.append((learner, seed, result))
    print(f"\n| learner | seed | env steps | updates | {header} | judged |")
    print("|---|---:|---:|---:|" + "---:|" * len(marks) + "---:|")
    for learner, seed, result in rows:
        cells = []
        for mark in marks:
            last = mark == marks[-1]  # the final evaluation, a batch past the budget
            before = [point for point in result["curve"] if last or point[1] <= mark]
            cells.append(f"{before[-1][2]:.2f} ({before[-1][0]:,})" if before else "-")
        print(
            f"| {PUSH_PEERS[learner]} | {seed} | {result['env_steps']:,} | {result['updates']:,} | "
            f"{' | '.join(cells)} | **{result['judged']:.2f}** |"
        )


def time_update(cfg, precision: str = "fp32", repeats: int = 200) -> tuple[float, float]:
    """Seconds per HER sample + relabel and per ``algorithm.update`` of one batch, after 5 collector
    batches of the acting policy and 20 warm-up updates (one torch thread)."""
    from torchrl.collectors import Collector

    from rltorch.algorithms import build_algorithm
    from rltorch.envs.build import build_env, env_info

    env = build_env(cfg.env, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    algorithm.precision = precision  # set after the build: timed even where training refuses bf16
    frames = int(cfg.algo.frames_per_batch)  # whole episodes per copy, as HER needs
    collector = Collector(env, algorithm.acting_policy, frames_per_batch=frames, total_frames=5 * frames)
    for batch in collector:
        algorithm.replay_buffer.extend(algorithm.transitions(batch))
    collector.shutdown()
    buffer = algorithm.replay_buffer
    with algorithm.update_precision():
        for _ in range(20):
            algorithm.update(algorithm.prepare(buffer.sample()))
        began = time.perf_counter()
        for _ in range(repeats):
            buffer.sample()
        sample = (time.perf_counter() - began) / repeats
        batch = algorithm.prepare(buffer.sample())
        began = time.perf_counter()
        for _ in range(repeats):
            algorithm.update(batch)
        update = (time.perf_counter() - began) / repeats
    env.close()
    return sample, update


def update_precision(pairs: int = 3) -> None:
    """FetchPush's update (experiment=fetch_push: batch 512, 2 x 256) in float32 and under
    ``train.precision=bf16``, in ``pairs`` alternating pairs (a shared machine's speed drifts)."""
    import torch

    from rltorch.algorithms.base import has_native_bf16
    from rltorch.training import compose_config

    torch.set_num_threads(1)
    cfg = compose_config(["experiment=fetch_push", "logger=quiet"])
    native = has_native_bf16("cpu")
    print(f"CPU: {torch.backends.cpu.get_cpu_capability()}, bfloat16 matrix units: {native}; one thread\n")
    label = "bf16" if native else "bf16 (emulated: training refuses it on this CPU)"
    print(f"| pair | fp32 ms per update | {label} ms per update | x float32's speed |\n|---:|---:|---:|---:|")
    for pair in range(1, pairs + 1):
        full = time_update(cfg, "fp32", repeats=150)[1]
        mixed = time_update(cfg, "bf16", repeats=150 if native else 5)[1]
        print(f"| {pair} | {full * 1e3:.2f} | {mixed * 1e3:.2f} | {full / mixed:.2f} |", flush=True)


def her_sampling(stored: int = 300_000, pairs: int = 2, repeats: int = 300) -> None:
    """A HER sample + relabel of 512 from ``stored`` Push-shaped transitions (written 20,000 at a
    time, then one 200-transition batch, as training writes), TorchRL's ``HERReplayBuffer`` against
    the project's ``HindsightReplayBuffer`` in alternating pairs, one thread."""
    import torch
    from tensordict import TensorDict
    from torchrl.data import HERReplayBuffer, LazyTensorStorage

    from rltorch.algorithms.replay import HindsightReplayBuffer

    torch.set_num_threads(1)
    torch.manual_seed(0)
    done = torch.zeros(stored, 1, dtype=torch.bool)
    done[49::50] = True
    flag = torch.zeros(stored, 1, dtype=torch.bool)

    def step_keys() -> dict:
        return {
            "observation": torch.randn(stored, 25),
            "achieved_goal": torch.randn(stored, 3),
            "desired_goal": torch.randn(stored, 3),
        }

    data = TensorDict(
        {
            **step_keys(),
            "action": torch.randn(stored, 4),
            "next": {**step_keys(), "reward": torch.zeros(stored, 1), "done": done, "terminated": flag},
        },
        batch_size=[stored],
    )

    def reward(batch):
        distance = (batch.get(("next", "achieved_goal")) - batch.get("desired_goal")).norm(
            dim=-1, keepdim=True
        )
        return -(distance > 0.05).float()

    print(f"| pair | buffer | ms per sample of 512 at {stored:,} transitions |\n|---:|---|---:|")
    for pair in range(1, pairs + 1):
        for buffer_class in (HERReplayBuffer, HindsightReplayBuffer):
            buffer = buffer_class(
                reward,
                her_ratio=0.8,
                strategy="future",
                goal_key="desired_goal",
                achieved_goal_key=("next", "achieved_goal"),
                storage=LazyTensorStorage(1_000_000),
                batch_size=512,
            )
            for start in range(0, stored, 20_000):
                buffer.extend(data[start : start + 20_000])
            buffer.extend(data[:200])
            buffer.sample()
            began = time.perf_counter()
            for _ in range(repeats):
                buffer.sample()
            elapsed = (time.perf_counter() - began) / repeats
            print(f"| {pair} | {buffer_class.__name__} | {elapsed * 1e3:.2f} |", flush=True)


def throughput() -> None:
    """Env steps/s and updates/s, each measured alone in this process (one torch thread)."""
    import gymnasium as gym
    import gymnasium_robotics  # noqa: F401
    import torch
    from torchrl.collectors import Collector, MultiSyncCollector

    from rltorch.algorithms import build_algorithm
    from rltorch.envs import make_env
    from rltorch.envs.build import build_env, env_info
    from rltorch.training import compose_config

    torch.set_num_threads(1)
    steps = 3000
    rows = []
    for env_id in (ENV_ID, "FetchPush-v4"):
        raw = gym.make(env_id)
        raw.reset(seed=0)
        began = time.perf_counter()
        for _ in range(steps):
            _, _, _, truncated, _ = raw.step(raw.action_space.sample())
            if truncated:
                raw.reset()
        rows.append((f"raw gymnasium {env_id}, 1 env, this process", steps / (time.perf_counter() - began)))
        raw.close()

    def rate(env, label: str) -> None:
        env.rollout(50, break_when_any_done=False)
        began = time.perf_counter()
        data = env.rollout(steps // env.batch_size[0], break_when_any_done=False)
        rows.append((label, data.numel() / (time.perf_counter() - began)))
        env.close()

    for copies in (1, 2, 4):
        rate(
            make_env("fetch_reach", batch_size=copies, seed=0),
            f"FetchEnv sync, {copies} copies, this process",
        )
    rate(make_env("fetch_push", batch_size=4, seed=0), "FetchEnv FetchPush-v4 sync, 4 copies, this process")
    for copies in (2,):
        rate(
            make_env("fetch_reach", batch_size=copies, seed=0, vectorization="async"),
            f"FetchEnv async, {copies} copies in {copies} worker processes",
        )

    cfg = compose_config(["experiment=fetch_reach", "logger=quiet"])
    env = build_env(cfg.env, seed=0, discrete=False)
    algorithm = build_algorithm(cfg, env_info(cfg.env, env))
    collector = Collector(env, algorithm.acting_policy, frames_per_batch=100, total_frames=steps + 100)
    began = None
    for index, _ in enumerate(collector):
        if index == 0:
            began = time.perf_counter()
    rows.append(
        ("training collector, acting policy, 2 copies, this process", steps / (time.perf_counter() - began))
    )
    collector.shutdown()

    from rltorch.training.collectors import build_collector, shutdown_collector
    from rltorch.training.parts import build_parts

    async_cfg = compose_config(["experiment=fetch_reach", "logger=quiet", "collector.backend=async"])
    parts = build_parts(async_cfg, env_seed=0)
    collector = build_collector(async_cfg, parts, random_frames=0)
    began = None
    for index, _ in enumerate(collector):
        if index == 0:
            began = time.perf_counter()
        if index * 100 >= steps:
            break
    rows.append(
        ("collector.backend=async: 2 copies in 1 worker process", steps / (time.perf_counter() - began))
    )
    shutdown_collector(collector, 1)
    parts.env.close()

    def make():
        from rltorch.envs import make_env as make

        return make("fetch_reach", batch_size=1)

    multi = MultiSyncCollector(
        [make, make], algorithm.acting_policy, frames_per_batch=100, total_frames=steps + 100
    )
    began = None
    for index, _ in enumerate(multi):
        if index == 0:
            began = time.perf_counter()
    rows.append(("MultiSyncCollector, 2 worker processes x 1 copy", steps / (time.perf_counter() - began)))
    shutdown_collector(multi, 1)

    for experiment, hidden, batch_size in (
        ("fetch_reach", "[64,64]", 256),
        ("fetch_reach", "[256,256,256]", 256),
        ("fetch_push", "[256,256,256]", 512),
    ):
        cfg = compose_config(
            [
                f"experiment={experiment}",
                "logger=quiet",
                f"approximator.hidden={hidden}",
                f"actor.hidden={hidden}",
                f"algo.batch_size={batch_size}",
            ]
        )
        sample, update = time_update(cfg)
        rows.append(
            (
                f"{experiment}: HER sample (batch {batch_size}), then DDPG update with {hidden} networks: updates/s",
                1 / (sample + update),
            )
        )
        rows.append(
            (
                f"  of which HER sample + relabel ms / DDPG update ms ({experiment}, {hidden}, batch {batch_size})",
                f"{sample * 1e3:.2f} / {update * 1e3:.2f}",
            )
        )
    print("| what | per second |\n|---|---:|")
    for label, value in rows:
        print(f"| {label} | {value if isinstance(value, str) else f'{value:,.0f}'} |")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--learners",
        nargs="+",
        default=["ddpg_her", "ddpg_her_large", "q_her", "sac_her", "sb3_sac"],
        choices=list(NAMES),
    )
    parser.add_argument("--max-steps", type=int, default=0, help="per-learner cap (0: the learner's default)")
    parser.add_argument("--throughput", action="store_true", help="print the throughput table instead")
    parser.add_argument(
        "--her-sampling",
        action="store_true",
        help="time a HER sample of 512 at 300k transitions, TorchRL's buffer against the project's, instead",
    )
    parser.add_argument(
        "--update-precision",
        action="store_true",
        help="time FetchPush's update in fp32 and bf16 (train.precision) instead",
    )
    parser.add_argument("--push", action="store_true", help="FetchPush-v4 for --minutes per seed instead")
    parser.add_argument("--minutes", type=float, default=60.0, help="--push: budget per seed (see --clock)")
    parser.add_argument(
        "--clock",
        choices=["wall", "training"],
        default="wall",
        help="--push: --minutes of wall time (evaluations included) or of training alone",
    )
    parser.add_argument(
        "--task",
        default="fetch_push",
        choices=["fetch_push", "fetch_pick_and_place", "fetch_slide"],
        help="--push: the Fetch task trained with experiment=fetch_push's settings",
    )
    parser.add_argument(
        "--out", type=Path, default=ROOT / "runs" / "bench_fetch_push", help="--push: run directories"
    )
    parser.add_argument(
        "--judge",
        type=Path,
        nargs="+",
        help="judge these Fetch run directories on --goals unseen goals instead",
    )
    parser.add_argument("--goals", type=int, default=100, help="--judge, --push: number of unseen goals")
    parser.add_argument(
        "--override", nargs="*", default=[], help="--push: config overrides after experiment=fetch_push's own"
    )
    parser.add_argument("--best", action="store_true", help="--judge: the kept policy (best.pt)")
    parser.add_argument(
        "--push-peers",
        nargs="*",
        choices=list(PUSH_PEERS),
        help="FetchPush-v4 for --minutes per run: rltorch, SB3 SAC + HER and TQC + HER side by side (all if none named)",
    )
    parser.add_argument(
        "--worker", choices=[*NAMES, *(f"push:{name}" for name in PUSH_PEERS)], help=argparse.SUPPRESS
    )
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker and args.worker.startswith("push:"):
        result = worker_push_peer(args.worker.removeprefix("push:"), args.seed, args.minutes, args.goals)
        args.result.write_text(json.dumps(result))
        return
    if args.worker:
        cap = args.max_steps or CAPS[args.worker]
        if args.worker in PRESETS:
            with tempfile.TemporaryDirectory() as tmp:
                result = worker_rltorch(args.worker, args.seed, cap, Path(tmp) / "run")
        else:
            result = worker_sb3(args.seed, cap)
        args.result.write_text(json.dumps(result))
        return
    print(f"command: python {' '.join(sys.argv)}")
    if args.throughput:
        throughput()
        return
    if args.update_precision:
        update_precision()
        return
    if args.her_sampling:
        her_sampling()
        return
    if args.push_peers is not None:
        push_peers(args.push_peers or list(PUSH_PEERS), args.seeds, args.minutes, args.goals)
        return
    if args.judge:
        judge_runs(args.judge, args.goals, args.best)
        return
    if args.push:
        rows = [
            push(
                seed,
                args.minutes,
                args.out / f"{args.task}_seed{seed}_{int(time.time())}",
                args.task,
                args.goals,
                args.override,
                args.clock,
            )
            for seed in args.seeds
        ]
        push_table(rows, args.goals)
        return
    print(
        f"eval every {EVAL_EVERY} env steps x {EVAL_EPISODES} deterministic episodes, stop at success >= {THRESHOLD}; "
        "1 thread per process, one process at a time\n",
        flush=True,
    )
    rows = []
    for learner in args.learners:
        for seed in args.seeds:
            result = {"learner": learner, "seed": seed, **run_worker(__file__, learner, seed, args.max_steps)}
            rows.append(result)
            print(json.dumps(result), flush=True)
    print(
        "\n| learner | seed | env steps to 0.95 | startup s | train s | whole s | judged on 20 unseen goals |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        whole = None if row["train_s"] is None else row["startup_s"] + row["train_s"]
        print(
            f"| {NAMES[row['learner']]} | {row['seed']} | {fmt(row['steps_to'], 'd')} | {row['startup_s']:.1f} | "
            f"{fmt(row['train_s'], '.1f')} | {fmt(whole, '.1f')} | {row['judged']:.2f} |"
        )
    medians = {}
    print()
    for learner in args.learners:
        mine = [r for r in rows if r["learner"] == learner]
        reached = [r for r in mine if r["train_s"] is not None]
        medians[learner] = (
            statistics.median(r["train_s"] for r in reached) if len(reached) == len(mine) else None
        )
        passed = sum(r["judged"] >= THRESHOLD for r in mine)
        print(
            f"{NAMES[learner]}: {len(reached)}/{len(mine)} reach {THRESHOLD}; median "
            f"{fmt(statistics.median([r['steps_to'] for r in reached]) if reached else None, '.0f')} env steps, "
            f"{fmt(medians[learner], '.1f')} s training; judged >= {THRESHOLD} in {passed}/{len(mine)}"
        )
        bounded = [r["head_max_abs"] for r in mine if r.get("head_max_abs") is not None]
        if bounded and cfg_gamma(learner) is not None:
            print(
                f"  max|theta| of the final head: {', '.join(f'{v:.2f}' for v in bounded)} "
                f"(averaging bound r_max / (1 - gamma) = {1 / (1 - cfg_gamma(learner)):.0f} from theta_0 = 0)"
            )
    if medians.get("sb3_sac"):
        for learner in PRESETS:
            if medians.get(learner) is not None:
                print(
                    f"training time ratio {learner} / SB3 SAC: {medians[learner] / medians['sb3_sac']:.2f} (goal <= 0.5)"
                )


if __name__ == "__main__":
    main()
