"""The env of a config: ``build_env`` (copies, dtype, step limit, the action grid of a discrete learner)
and ``env_info`` (what the learners and the app need to know of it, from its specs and the
capabilities it declares, :mod:`rltorch.envs.spec`)."""

from __future__ import annotations

import inspect

import torch
from torchrl.data import Bounded
from torchrl.envs import DoubleToFloat, StepCounter, TransformedEnv

from rltorch.approximators import (
    ActionGrid,
)
from rltorch.envs import ENVIRONMENTS, make_env
from rltorch.envs.spec import EnvInfo, describe_env
from rltorch.errors import ConfigError

DEFAULT_MAX_STEPS = 1000


def _accepts(factory, name: str) -> bool:
    """Whether ``factory`` takes the keyword ``name``; an env class is read through its
    ``__init__`` (TorchRL's env metaclass hides the class's own signature behind ``*args, **kwargs``)."""
    try:
        target = factory.__init__ if inspect.isclass(factory) else factory
        return name in inspect.signature(target).parameters
    except (TypeError, ValueError):
        return False


def build_env(
    cfg_env,
    *,
    num_envs: int | None = None,
    seed: int | None = None,
    device: str = "cpu",
    discrete: bool = True,
    algorithm: str = "approx_q",
    kwargs_override: dict | None = None,
    max_steps: int | None = None,
) -> TransformedEnv:
    """The env of ``cfg.env`` with ``num_envs`` copies (``kwargs_override``: constructor arguments
    over ``env.kwargs``, as ``eval.env_kwargs`` gives the evaluation env; ``max_steps``: its
    episode length over ``env.max_steps``, as ``eval.max_steps`` gives it).

    ``discrete=True``: the action is an index (a continuous action space becomes a grid of
    ``env.num_actions`` values per dimension); ``discrete=False``: the env's own continuous
    action, and an env without one is a ConfigError naming ``algorithm``.
    """
    if cfg_env.name not in ENVIRONMENTS:
        raise ConfigError(f"env.name={cfg_env.name!r} is unknown; available: {sorted(ENVIRONMENTS)}")
    num_envs = int(cfg_env.num_envs if num_envs is None else num_envs)
    if num_envs < 1:
        raise ConfigError(f"env.num_envs must be >= 1, got {num_envs}")
    factory = ENVIRONMENTS[cfg_env.name]
    kwargs = {**(cfg_env.kwargs or {}), **(kwargs_override or {})}
    source = "env.kwargs + eval.env_kwargs" if kwargs_override else "env.kwargs"
    step_limit = None
    max_steps = cfg_env.max_steps if max_steps is None else max_steps
    if max_steps is not None:
        if _accepts(factory, "max_steps"):
            kwargs["max_steps"] = int(max_steps)
        else:
            step_limit = int(max_steps)
    try:
        base = make_env(cfg_env.name, batch_size=num_envs, seed=seed, **kwargs)
    except TypeError as error:
        raise ConfigError(f"{source}={kwargs} do not fit env {cfg_env.name!r}: {error}") from None
    except ConfigError as error:
        if not kwargs_override:
            raise
        raise ConfigError(f"the evaluation env ({source}): {error}") from None
    env = TransformedEnv(base)
    if (
        any(spec.dtype == torch.float64 for spec in base.full_observation_spec.values(True, True))
        or base.full_reward_spec["reward"].dtype == torch.float64
    ):
        env.append_transform(DoubleToFloat())
    if step_limit is not None:
        env.append_transform(StepCounter(max_steps=step_limit))
    action_spec = base.full_action_spec_unbatched["action"]
    continuous = isinstance(action_spec, Bounded) and action_spec.dtype.is_floating_point
    if not discrete and not continuous:
        raise ConfigError(
            f"algo={algorithm!r} needs a continuous (bounded) action space; env {cfg_env.name!r} has "
            f"discrete actions ({type(action_spec).__name__}): use algo=approx_q, or a continuous env "
            f"(pendulum, gym_pendulum, dc_motor_pendulum, cartpole, lqr, space, muscle_arm, the Fetch tasks)"
        )
    if discrete and continuous:
        env.append_transform(ActionGrid(cfg_env.num_actions))
    return env.to(device)


def env_info(cfg_env, env: TransformedEnv) -> EnvInfo:
    """Reads the specs of a built env (see :func:`build_env`) and the capabilities its base env
    declares (:func:`~rltorch.envs.spec.describe_env`)."""
    grid = next((t for t in env.transform if isinstance(t, ActionGrid)), None)
    action_spec = env.full_action_spec_unbatched["action"]
    base_action = env.base_env.full_action_spec_unbatched["action"]
    continuous = isinstance(base_action, Bounded) and base_action.dtype.is_floating_point
    discrete = grid is not None or not continuous
    num_actions = 0
    if discrete:
        num_actions = grid.num_actions if grid is not None else int(action_spec.space.n)
    action_low = base_action.space.low.float().reshape(-1) if continuous else None
    action_high = base_action.space.high.float().reshape(-1) if continuous else None
    obs_spec = env.full_observation_spec_unbatched["observation"]
    low = high = None
    if isinstance(obs_spec, Bounded):
        low, high = obs_spec.space.low.float(), obs_spec.space.high.float()
    observation_keys = env.full_observation_spec_unbatched.keys()
    capabilities = describe_env(env.base_env)
    goals = capabilities.goals
    max_steps = cfg_env.max_steps or capabilities.episode_steps
    return EnvInfo(
        name=cfg_env.name,
        num_actions=num_actions,
        observation_dim=obs_spec.shape[-1] if obs_spec.shape else 1,
        observation_low=low,
        observation_high=high,
        action_values=None if grid is None else grid.grid.clone(),
        state=capabilities.state,
        num_states=None if capabilities.mdp is None else capabilities.mdp.num_states,
        max_steps=int(max_steps or DEFAULT_MAX_STEPS),
        action_low=action_low,
        action_high=action_high,
        discrete=discrete,
        goal_dim=0 if goals is None else goals.dim,
        goal_reward=None if goals is None else goals.reward,
        has_success="is_success" in observation_keys,
        model=capabilities.model,
        dt=capabilities.dt,
        physical_state_names=capabilities.physical_state_names,
        can_snapshot=capabilities.can_snapshot,
        can_render=capabilities.can_render,
        terminates=capabilities.is_terminal is not None or capabilities.mdp is not None,
    )
