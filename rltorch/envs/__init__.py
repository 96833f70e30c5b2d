"""Environments: batched TorchRL envs that declare what they offer beyond TorchRL's specs (their
exact models, state box, goals, snapshots, ...) in ``capabilities()``: :mod:`rltorch.envs.spec`."""

from __future__ import annotations

import functools
from collections.abc import Callable

from torchrl.envs import EnvBase

from rltorch.envs.cartpole import CartPoleEnv
from rltorch.envs.cascade import CascadeCartPoleEnv
from rltorch.envs.cleaning_robot import CleaningRobotEnv, cleaning_robot_mdp
from rltorch.envs.divergence import DivergenceEnv, divergence_mdp, divergence_threshold
from rltorch.envs.fetch import FETCH_TASKS, FetchEnv, goal_reward, make_fetch
from rltorch.envs.finite import FiniteMDPEnv
from rltorch.envs.lqr import ScalarLQR, ScalarLQREnv
from rltorch.envs.maze import MazeEnv, maze_mdp
from rltorch.envs.muscle_arm import MuscleArmEnv
from rltorch.envs.pendulum import DCMotorPendulumEnv, TorchPendulumEnv
from rltorch.envs.space import SpaceEnv
from rltorch.envs.spec import EnvCapabilities, attach_capabilities, describe_env
from rltorch.errors import ConfigError


def _gym_pendulum_capabilities() -> EnvCapabilities:
    """Pendulum-v1 is TorchPendulumEnv's physics: its state box; Gymnasium truncates at 200 steps."""
    return EnvCapabilities(state=TorchPendulumEnv.state_space(), episode_steps=200)


def _gym_pendulum(batch_size=(), seed=None, vectorization: str = "async", **kwargs) -> EnvBase:
    """Gymnasium's Pendulum-v1 through TorchRL; ``batch_size=N`` gives N copies.

    ``vectorization="async"`` (TorchRL's ``num_envs``: one process per copy) or ``"sync"`` (a
    ``SyncVectorEnv`` in this process, far cheaper for a cheap env on few cores).
    """
    from torchrl.envs import GymEnv, GymWrapper

    if vectorization not in ("async", "sync"):
        raise ConfigError(f"vectorization={vectorization!r} is not one of ['async', 'sync']")
    num_envs = int(batch_size[0] if isinstance(batch_size, tuple | list) and batch_size else batch_size or 0)
    if num_envs and vectorization == "sync":
        import gymnasium as gym

        vector_env = gym.vector.SyncVectorEnv(
            [lambda: gym.make("Pendulum-v1", **kwargs)] * num_envs,
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        )
        env = GymWrapper(vector_env)
    elif num_envs:
        env = GymEnv("Pendulum-v1", num_envs=num_envs, **kwargs)
    else:
        env = GymEnv("Pendulum-v1", **kwargs)
    if seed is not None:
        env.set_seed(int(seed))
    return attach_capabilities(env, _gym_pendulum_capabilities)


ENVIRONMENTS: dict[str, Callable[..., EnvBase]] = {
    "cleaning_robot": CleaningRobotEnv,
    "maze": MazeEnv,
    "divergence": DivergenceEnv,
    "pendulum": TorchPendulumEnv,
    "dc_motor_pendulum": DCMotorPendulumEnv,
    "gym_pendulum": _gym_pendulum,
    "cartpole": CartPoleEnv,
    "cartpole_cascade": CascadeCartPoleEnv,
    "lqr": ScalarLQREnv,
    "space": SpaceEnv,
    "muscle_arm": MuscleArmEnv,
    **{task: make_fetch(task) for task in FETCH_TASKS},
}


def make_env(name: str, **kwargs) -> EnvBase:
    """Build a registered environment by name; an unknown name lists the known ones."""
    if name not in ENVIRONMENTS:
        raise ConfigError(f"env {name!r} is unknown; available: {sorted(ENVIRONMENTS)}")
    return ENVIRONMENTS[name](**kwargs)


@functools.cache
def envs_declaring(capability: str) -> tuple[str, ...]:
    """The registered envs whose :class:`EnvCapabilities` (built once, unbatched, with the registry's
    defaults) declare ``capability`` (a field that is set: not None, not False); envs that cannot be
    built here (a missing simulator) are left out. For error messages."""
    if capability not in EnvCapabilities.__dataclass_fields__:
        raise ValueError(
            f"{capability!r} is no field of EnvCapabilities: {list(EnvCapabilities.__dataclass_fields__)}"
        )
    names = []
    for name in sorted(ENVIRONMENTS):
        try:
            env = make_env(name)
        except Exception:  # e.g. no MuJoCo: the env is not available here, so not worth naming
            continue
        try:
            if getattr(describe_env(env), capability) not in (None, False):
                names.append(name)
        finally:
            env.close()
    return tuple(names)


__all__ = [
    "ENVIRONMENTS",
    "CartPoleEnv",
    "CascadeCartPoleEnv",
    "CleaningRobotEnv",
    "DCMotorPendulumEnv",
    "DivergenceEnv",
    "EnvCapabilities",
    "FETCH_TASKS",
    "FetchEnv",
    "FiniteMDPEnv",
    "MazeEnv",
    "MuscleArmEnv",
    "ScalarLQR",
    "ScalarLQREnv",
    "SpaceEnv",
    "TorchPendulumEnv",
    "cleaning_robot_mdp",
    "describe_env",
    "divergence_mdp",
    "divergence_threshold",
    "envs_declaring",
    "goal_reward",
    "make_env",
    "maze_mdp",
]
