"""The Fetch robot-arm tasks of gymnasium-robotics (v4, MuJoCo) as batched, goal-conditioned TorchRL envs.

Plappert et al. 2018: a 7-DoF arm moves its gripper (Reach) or a block (Push, PickAndPlace,
Slide) to a goal g drawn at every reset; the action is a 4-D displacement and gripper command in
[-1, 1]; the reward is -[||achieved - g|| > 0.05] (sparse) or -||achieved - g|| (dense); an
episode is truncated after 50 steps and never terminates, so learners bootstrap through its end.

:class:`FetchEnv` steps ``num_envs`` copies through one gymnasium vector env, in this process
(``vectorization="sync"``) or one worker process per copy (``"async"``), with gymnasium's
autoreset disabled: a finished copy is reset by TorchRL's partial ``_reset``, so
``("next", ...)`` always holds the true last state of an episode (what hindsight relabelling
reads). Keys: ``observation``, ``achieved_goal``, ``desired_goal`` (float32) and ``is_success``
(bool, the env's own ``info["is_success"]``). :func:`goal_reward` is the tasks' ``compute_reward``
in torch, for relabelled goals.
"""

from __future__ import annotations

import functools
import json
import os

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from rltorch.envs.spec import ACHIEVED_GOAL, DESIRED_GOAL, EnvCapabilities, GoalConditioning
from rltorch.errors import ConfigError, check_finite_action

FETCH_TASKS: dict[str, str] = {
    "fetch_reach": "FetchReach",
    "fetch_push": "FetchPush",
    "fetch_pick_and_place": "FetchPickAndPlace",
    "fetch_slide": "FetchSlide",
}
REWARD_TYPES = ("sparse", "dense")
VECTORIZATIONS = ("sync", "async")
DISTANCE_THRESHOLD = 0.05  # every Fetch task's success radius (m)
EPISODE_STEPS = 50


def fetch_env_id(task: str, reward_type: str = "sparse") -> str:
    """``fetch_push``, ``dense`` -> ``gymnasium_robotics:FetchPushDense-v4`` (v4 only: v3 is broken upstream)."""
    if task not in FETCH_TASKS:
        raise ConfigError(f"Fetch task {task!r} is unknown; available: {sorted(FETCH_TASKS)}")
    if reward_type not in REWARD_TYPES:
        raise ConfigError(f"env.kwargs.reward_type={reward_type!r} is not one of {list(REWARD_TYPES)}")
    suffix = "Dense" if reward_type == "dense" else ""
    return f"gymnasium_robotics:{FETCH_TASKS[task]}{suffix}-v4"


def goal_reward(
    achieved_goal: torch.Tensor,
    desired_goal: torch.Tensor,
    reward_type: str = "sparse",
    threshold: float = DISTANCE_THRESHOLD,
) -> torch.Tensor:
    """r = -[||a - g|| > threshold] (sparse) or -||a - g|| (dense), over the last dim, keepdim: Fetch's ``compute_reward``."""
    distance = torch.linalg.vector_norm(achieved_goal - desired_goal, dim=-1, keepdim=True)
    if reward_type == "dense":
        return -distance
    return -(distance > threshold).to(achieved_goal.dtype)


def _gym_fetch(env_id: str, max_steps: int, render: bool, size: int):
    import gymnasium as gym

    kwargs = {"max_episode_steps": max_steps}
    if render:
        kwargs.update(render_mode="rgb_array", width=size, height=size)
    return _snapshot_wrapper()(gym.make(env_id, **kwargs))


@functools.cache
def _snapshot_wrapper():
    import gymnasium as gym

    class Snapshots(gym.Wrapper):
        """The exact state of one Fetch copy as plain data: MuJoCo's integration state (qpos,
        qvel, act, warm start, mocap, time, ...) plus the body poses the next action reads
        (``reset_mocap2body_xpos`` reads ``xpos``/``xquat`` before MuJoCo recomputes them), the
        goal, the numpy generator and the time-limit counter. Works through ``vector_env.call``,
        so in worker processes too."""

        snapshot_to_load = None

        def snapshot(self) -> dict:
            import mujoco

            env = self.env.unwrapped
            spec = mujoco.mjtState.mjSTATE_INTEGRATION
            physics = np.empty(mujoco.mj_stateSize(env.model, spec))
            mujoco.mj_getState(env.model, env.data, physics, spec)
            return {
                "physics": physics,
                "xpos": env.data.xpos.copy(),
                "xquat": env.data.xquat.copy(),
                "goal": np.asarray(env.goal, dtype=np.float64).copy(),
                "rng": json.dumps(env.np_random.bit_generator.state),
                "elapsed_steps": int(self.env.get_wrapper_attr("_elapsed_steps") or 0),
            }

        def load_snapshot(self) -> None:
            import mujoco

            snapshot, self.snapshot_to_load = self.snapshot_to_load, None
            env = self.env.unwrapped
            mujoco.mj_setState(env.model, env.data, snapshot["physics"], mujoco.mjtState.mjSTATE_INTEGRATION)
            env.data.xpos[:] = snapshot["xpos"]
            env.data.xquat[:] = snapshot["xquat"]
            env.goal = np.asarray(snapshot["goal"]).copy()
            env.np_random.bit_generator.state = json.loads(snapshot["rng"])
            self.env.set_wrapper_attr("_elapsed_steps", int(snapshot["elapsed_steps"]))

    return Snapshots


class FetchEnv(EnvBase):
    """``num_envs`` copies of one Fetch task behind TorchRL's env API (keys: module docstring)."""

    batch_locked = True

    def __init__(
        self,
        task: str = "fetch_reach",
        *,
        batch_size=(),
        seed: int | None = None,
        reward_type: str = "sparse",
        vectorization: str = "sync",
        max_steps: int = EPISODE_STEPS,
        render_size: int = 0,
        device="cpu",
    ):
        import gymnasium as gym

        env_id = fetch_env_id(task, reward_type)
        if vectorization not in VECTORIZATIONS:
            raise ConfigError(
                f"env.kwargs.vectorization={vectorization!r} is not one of {list(VECTORIZATIONS)}"
            )
        if int(max_steps) < 1:
            raise ConfigError(f"env.max_steps must be >= 1, got {max_steps}")
        if render_size and int(render_size) < 16:
            raise ConfigError(f"render_size must be 0 (no rendering) or >= 16 pixels, got {render_size}")
        shape = tuple(batch_size) if isinstance(batch_size, tuple | list | torch.Size) else (int(batch_size),)
        shape = shape if shape and shape[0] else (1,)
        if len(shape) != 1:
            raise ConfigError(f"FetchEnv takes a 1-D batch_size (num_envs,), got {shape}")
        super().__init__(batch_size=torch.Size(shape), device=device)
        self.task, self.reward_type, self.max_steps = task, reward_type, int(max_steps)
        self.num_envs = shape[0]
        os.environ.setdefault("MUJOCO_GL", "egl")
        factories = [
            lambda: _gym_fetch(env_id, self.max_steps, bool(render_size), int(render_size))
        ] * self.num_envs
        vector = gym.vector.SyncVectorEnv if vectorization == "sync" else gym.vector.AsyncVectorEnv
        self.vector_env = vector(factories, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
        spaces = self.vector_env.single_observation_space
        n = self.num_envs
        dims = {key: int(spaces[key].shape[0]) for key in ("observation", ACHIEVED_GOAL, DESIRED_GOAL)}
        self.observation_spec = Composite(
            **{
                key: Unbounded(shape=(n, dim), dtype=torch.float32, device=device)
                for key, dim in dims.items()
            },
            is_success=Binary(n=1, shape=(n, 1), dtype=torch.bool, device=device),
            shape=(n,),
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(n, 4), dtype=torch.float32, device=device)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=device)
        self.done_spec = Composite(
            **{
                key: Binary(n=1, shape=(n, 1), dtype=torch.bool, device=device)
                for key in ("done", "terminated", "truncated")
            },
            shape=(n,),
        )
        self._pending_seed = None if seed is None else int(seed)

    # -- TorchRL hooks --------------------------------------------------------------------------
    def _set_seed(self, seed: int | None):
        self._pending_seed = None if seed is None else int(seed)
        return seed

    def _observation(self, obs: dict, success: np.ndarray) -> dict:
        out = {
            key: torch.as_tensor(obs[key], dtype=torch.float32, device=self.device)
            for key in ("observation", ACHIEVED_GOAL, DESIRED_GOAL)
        }
        out["is_success"] = torch.as_tensor(success, device=self.device).reshape(self.num_envs, 1).bool()
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict:
            mask = tensordict.get("_reset").reshape(self.num_envs).cpu().numpy()
        seed, self._pending_seed = self._pending_seed, None
        if mask is None or mask.all() or seed is not None:
            obs, _ = self.vector_env.reset(seed=seed)
            fresh = obs
        else:
            fresh, _ = self.vector_env.reset(options={"reset_mask": mask.astype(np.bool_)})
        out = self._observation(fresh, np.zeros(self.num_envs, dtype=bool))
        done = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {**out, "done": done, "terminated": done.clone(), "truncated": done.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = check_finite_action(tensordict.get("action")).detach().cpu().numpy().astype(np.float64)
        obs, reward, terminated, truncated, info = self.vector_env.step(action)
        out = self._observation(obs, info["is_success"])
        shape = (self.num_envs, 1)
        terminated = torch.as_tensor(terminated, device=self.device).reshape(shape)
        truncated = torch.as_tensor(truncated, device=self.device).reshape(shape)
        return TensorDict(
            {
                **out,
                "reward": torch.as_tensor(reward, dtype=torch.float32, device=self.device).reshape(shape),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    # -- snapshots (exact resume) ---------------------------------------------------------------
    def snapshot(self) -> dict:
        """Every copy's exact state (see ``_snapshot_wrapper``), stacked: tensors and strings only."""
        copies = self.vector_env.call("snapshot")
        out = {
            key: torch.as_tensor(np.stack([copy[key] for copy in copies]))
            for key in ("physics", "xpos", "xquat", "goal", "elapsed_steps")
        }
        out["rng"] = [copy["rng"] for copy in copies]
        return out

    def load_snapshot(self, snapshot: dict) -> None:
        """Puts every copy back in the state :meth:`snapshot` saved (same task and ``num_envs``)."""
        if len(snapshot.get("rng", ())) != self.num_envs:
            raise ConfigError(
                f"env snapshot holds {len(snapshot.get('rng', ()))} Fetch copies; this env has {self.num_envs}"
            )
        copies = [
            {
                **{key: snapshot[key][i].numpy() for key in ("physics", "xpos", "xquat", "goal")},
                "elapsed_steps": int(snapshot["elapsed_steps"][i]),
                "rng": snapshot["rng"][i],
            }
            for i in range(self.num_envs)
        ]
        self.vector_env.set_attr("snapshot_to_load", copies)
        self.vector_env.call("load_snapshot")

    # -- models and rendering -------------------------------------------------------------------
    def capabilities(self) -> EnvCapabilities:
        """Goal conditioning with the task's reward of goals, snapshots, rendering, ``max_steps``."""
        goals = GoalConditioning(int(self.observation_spec[DESIRED_GOAL].shape[-1]), self.reward_function())
        return EnvCapabilities(goals=goals, can_snapshot=True, can_render=True, episode_steps=self.max_steps)

    def reward_function(self):
        """r(achieved, desired) of this task in torch (:func:`goal_reward` with its reward type)."""
        return functools.partial(goal_reward, reward_type=self.reward_type)

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        """The gymnasium env's own ``compute_reward`` (for checking :func:`goal_reward`)."""
        return self.vector_env.call("compute_reward", achieved_goal, desired_goal, {})[0]

    def render_frames(self) -> list[np.ndarray]:
        """One RGB frame [H, W, 3] per copy (the env must be built with ``render_size``)."""
        return list(self.vector_env.render())

    def close(self, *, raise_if_closed: bool = True) -> None:
        if not self.is_closed:
            self.vector_env.close()
        super().close(raise_if_closed=raise_if_closed)


def make_fetch(task: str):
    """A factory ``(batch_size=, seed=, **kwargs) -> FetchEnv`` for the env registry."""

    def factory(batch_size=(), seed=None, max_steps: int = EPISODE_STEPS, **kwargs) -> FetchEnv:
        return FetchEnv(task, batch_size=batch_size, seed=seed, max_steps=max_steps, **kwargs)

    factory.__name__ = f"make_{task}"
    factory.__doc__ = f"{FETCH_TASKS[task]}-v4 (gymnasium-robotics): see :class:`FetchEnv`."
    return factory
