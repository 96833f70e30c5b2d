"""The env interface: what the app may ask of an env beyond TorchRL's specs, declared by the env.

TorchRL's specs already say what an env reads and writes (observation, action bounds, reward,
done flags, ``is_success``). The rest each env declares in one :class:`EnvCapabilities`, returned
by its method ``capabilities()`` (a fresh value per call: it may depend on constructor arguments
and holds modules); the app asks through :func:`describe_env` only, never by probing attributes.
Capabilities, what they mean and who reads them:

- ``state`` (:class:`StateSpace`): the box of the physical state x and the maps observation -> x
  and back. Grid approximators (rbf, fuzzy, cmac) cover the box, the Q / policy surfaces span it,
  evaluation videos of the pendulums draw it (``render``).
- ``mdp`` (:class:`~rltorch.mdp.FiniteMDP`): the exact model of a finite env, whose ``state`` key
  is the index s in 0..S-1: one-hot features (``EnvInfo.num_states``), dynamic programming.
- ``dynamics(x, u) -> (x', r)``: the exact model of a torch plant, one step for any batch
  ([..., d], [..., a]) -> ([..., d], [..., 1]), on the ``state`` key; the step of the env itself.
- ``is_terminal(x) -> [..., 1] bool``: the terminal test of a plant's ``state`` (None: the plant
  never terminates; finite envs carry theirs in ``mdp.terminal``). A never-terminating plant
  with a declared state box offers its dynamics as the planners' model (:attr:`EnvCapabilities.model`,
  ``EnvInfo.model``: fuzzy Q-iteration, deck 000 slides 22 and 38-40).
- ``goals`` (:class:`GoalConditioning`): goal-conditioned envs (Fetch) write the achieved goal a
  and the desired goal g (keys :data:`ACHIEVED_GOAL`, :data:`DESIRED_GOAL`) and reward
  r = reward(a, g); the networks read [observation, g] and hindsight replay relabels g with a
  later a, its reward recomputed by ``reward``.
- ``can_snapshot``: ``snapshot() -> dict`` and ``load_snapshot(dict)`` save and restore what the
  env holds outside the tensordict (generators, buffers, simulator state): a checkpointed run
  resumes every copy exactly.
- ``can_render``: ``render_frames()`` gives one [H, W, 3] uint8 frame per copy of an env built
  with ``render_size`` pixels (evaluation videos; the app asks for :data:`VIDEO_SIZE`).
- ``dt``: seconds per env step, the time axis of trajectory plots (None: steps).
- ``episode_steps``: the default episode length, where the env truncates by itself (None:
  the app's default); ``env.max_steps`` overrides it.
- ``physical_state_names``: names of the entries of the ``state`` key where the env holds more
  than its observation shows (the cascade's cart), for trajectory plots.

A new env is one module whose class defines ``capabilities()``, one line in
``rltorch.envs.ENVIRONMENTS`` and one ``rltorch/conf/env/<name>.yaml``. An env of a foreign class (TorchRL's
``GymEnv`` for ``gym_pendulum``) gets its ``capabilities`` from the factory that builds it
(:func:`attach_capabilities`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn
from torchrl.envs import TransformedEnv

if TYPE_CHECKING:
    from rltorch.mdp import FiniteMDP

ACHIEVED_GOAL = "achieved_goal"
DESIRED_GOAL = "desired_goal"
VIDEO_SIZE = 240  # pixels of evaluation videos (a side)

Dynamics = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
GoalReward = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass
class StateSpace:
    """The box of an env's physical state, the input of grid features and of surface plots."""

    low: torch.Tensor
    high: torch.Tensor
    periodic: tuple[int, ...]
    names: tuple[str, ...]
    from_observation: nn.Module  # observation -> state
    to_observation: Callable[[torch.Tensor], torch.Tensor] | None  # state -> observation (surfaces)
    render: Callable[[torch.Tensor], np.ndarray] | None = None  # states [T, d] -> frames [T, 3, H, W] uint8


@dataclass(frozen=True)
class GoalConditioning:
    """A goal-conditioned env: ``dim``-sized achieved and desired goals, r = reward(a, g) [..., 1]."""

    dim: int
    reward: GoalReward


@dataclass(frozen=True)
class EnvCapabilities:
    """What an env offers the app beyond TorchRL's specs (each field: the module docstring)."""

    state: StateSpace | None = None
    mdp: FiniteMDP | None = None
    dynamics: Dynamics | None = None
    is_terminal: Callable[[torch.Tensor], torch.Tensor] | None = None
    goals: GoalConditioning | None = None
    can_snapshot: bool = False
    can_render: bool = False
    dt: float | None = None
    episode_steps: int | None = None
    physical_state_names: tuple[str, ...] | None = None

    @property
    def model(self) -> Dynamics | None:
        """The planners' model: the dynamics of a never-terminating plant with a declared state box."""
        if self.state is None or self.is_terminal is not None:
            return None
        return self.dynamics


@runtime_checkable
class DeclaresCapabilities(Protocol):
    """An env that declares its :class:`EnvCapabilities`."""

    def capabilities(self) -> EnvCapabilities: ...


def _base_env(env):
    while isinstance(env, TransformedEnv):
        env = env.base_env
    return env


def describe_env(env) -> EnvCapabilities:
    """The capabilities ``env`` declares (a ``TransformedEnv`` answers for its base env); a TypeError
    for an env that declares none."""
    env = _base_env(env)
    if not isinstance(env, DeclaresCapabilities):
        raise TypeError(
            f"{type(env).__name__} declares no capabilities: an env of rltorch.envs.ENVIRONMENTS defines "
            "capabilities() -> EnvCapabilities (see rltorch.envs.spec)"
        )
    return env.capabilities()


def attach_capabilities(env, capabilities: Callable[[], EnvCapabilities]):
    """Declares the capabilities of an env of a foreign class (TorchRL's ``GymEnv``) on its base
    env, where :func:`describe_env` reads them; returns ``env``."""
    _base_env(env).capabilities = capabilities
    return env


@dataclass
class EnvInfo:
    """What builders and the loop need to know of an env, read from its specs and its capabilities."""

    name: str
    num_actions: int
    observation_dim: int
    observation_low: torch.Tensor | None
    observation_high: torch.Tensor | None
    action_values: torch.Tensor | None  # [M, d] continuous action of each index (None: native discrete)
    state: StateSpace | None
    num_states: int | None  # finite envs: the index in key "state"
    max_steps: int
    action_low: torch.Tensor | None = None  # [d] bounds of the continuous action (None: native discrete)
    action_high: torch.Tensor | None = None
    discrete: bool = True  # the built env's action is an index in 0..num_actions-1
    goal_dim: int = 0  # goal-conditioned envs (Fetch): size of desired_goal / achieved_goal
    goal_reward: GoalReward | None = None  # r(achieved, desired)
    has_success: bool = False  # the env writes ``is_success``
    observation_key: str = "observation"  # what the networks read (NETWORK_INPUT behind a NetworkInput)
    model: Dynamics | None = None  # (next_state, reward) = dynamics(state, action): never-terminating plants
    dt: float | None = None  # seconds per env step (the time axis of trajectory plots)
    physical_state_names: tuple[str, ...] | None = None  # entries of key "state" (the cascade's cart)
    can_snapshot: bool = False  # snapshot() / load_snapshot(): exact resume of the copies between batches
    can_render: bool = False  # render_frames(): [N, H, W, 3] uint8 frames of every copy (videos)
    # the env can end an episode by itself (is_terminal, a finite MDP's terminal states)
    terminates: bool = False

    @property
    def action_dim(self) -> int:
        return 0 if self.action_low is None else int(self.action_low.numel())
