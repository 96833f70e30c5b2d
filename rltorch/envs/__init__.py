"""Environments: batched TorchRL envs that also expose their exact models where they have one."""

from __future__ import annotations

from collections.abc import Callable

from torchrl.envs import EnvBase

from rltorch.envs.cleaning_robot import CleaningRobotEnv, cleaning_robot_mdp
from rltorch.envs.divergence import DivergenceEnv, divergence_mdp, divergence_threshold
from rltorch.envs.finite import FiniteMDPEnv
from rltorch.envs.maze import MazeEnv, maze_mdp
from rltorch.envs.pendulum import DCMotorPendulumEnv, TorchPendulumEnv
from rltorch.errors import ConfigError


def _gym_pendulum(batch_size=(), seed=None, **kwargs) -> EnvBase:
    from torchrl.envs import GymEnv

    num_envs = int(batch_size[0] if isinstance(batch_size, tuple | list) and batch_size else batch_size or 0)
    env = GymEnv("Pendulum-v1", num_envs=num_envs, **kwargs) if num_envs else GymEnv("Pendulum-v1", **kwargs)
    if seed is not None:
        env.set_seed(int(seed))
    return env


ENVIRONMENTS: dict[str, Callable[..., EnvBase]] = {
    "cleaning_robot": CleaningRobotEnv,
    "maze": MazeEnv,
    "divergence": DivergenceEnv,
    "pendulum": TorchPendulumEnv,
    "dc_motor_pendulum": DCMotorPendulumEnv,
    "gym_pendulum": _gym_pendulum,
}


def make_env(name: str, **kwargs) -> EnvBase:
    """Build a registered environment by name; an unknown name lists the known ones."""
    if name not in ENVIRONMENTS:
        raise ConfigError(f"env {name!r} is unknown; available: {sorted(ENVIRONMENTS)}")
    return ENVIRONMENTS[name](**kwargs)


__all__ = [
    "ENVIRONMENTS", "CleaningRobotEnv", "DCMotorPendulumEnv", "DivergenceEnv", "FiniteMDPEnv", "MazeEnv",
    "TorchPendulumEnv", "cleaning_robot_mdp", "divergence_mdp", "divergence_threshold", "make_env", "maze_mdp",
]
