"""Builders from config: one function per concept (env, approximator, loss, exploration, ...).

The loop only sees their products: a TorchRL env whose action is an index in 0..M-1, a
``TensorDictModule`` around a :class:`~rltorch.approximators.LinearQ` (whatever its features), a
loss, an optimizer, a target updater and a replay buffer. Unknown names raise
:class:`~rltorch.errors.ConfigError` listing the known ones.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, RandomSampler, ReplayBuffer
from torchrl.envs import DoubleToFloat, StepCounter, TransformedEnv
from torchrl.modules import QValueModule
from torchrl.objectives import HardUpdate, SoftUpdate

from rltorch.approximators import (
    ActionGrid,
    FeatureMap,
    FuzzyGrid,
    LinearQ,
    MLPFeatures,
    OneHot,
    OnInput,
    RBFGrid,
    TileCoding,
)
from rltorch.envs import ENVIRONMENTS, make_env
from rltorch.envs.pendulum import DCMotorPendulumEnv, TorchPendulumEnv
from rltorch.errors import ConfigError, check_choice, check_positive
from rltorch.exploration import EpsilonSchedule
from rltorch.objectives import ApproxQLoss
from rltorch.objectives.approx_q import LOSS_FUNCTIONS, REDUCTIONS, TRUNK_MODES
from rltorch.objectives.functional import TARGETS, UPDATES
from rltorch.plots import pendulum_frames
from rltorch.training.exploration import EpsilonGreedy


class CosSinToAngle(nn.Module):
    """[cos th, sin th, thdot] -> [atan2(sin th, cos th), thdot]: the pendulum's physical state."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([torch.atan2(x[..., 1], x[..., 0]), x[..., 2]], -1)


class ScaleToUnitBox(nn.Module):
    """x -> 2 (x - low) / (high - low) - 1, so a box [low, high] maps to [-1, 1]^d."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        self.register_buffer("low", low.float())
        self.register_buffer("scale", 2.0 / (high - low).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x.to(self.low.dtype) - self.low) * self.scale - 1.0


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


@dataclass
class EnvInfo:
    """What builders and the loop need to know of an env, read from its specs."""

    name: str
    num_actions: int
    observation_dim: int
    observation_low: torch.Tensor | None
    observation_high: torch.Tensor | None
    action_values: torch.Tensor | None  # [M, d] continuous action of each index (None: native discrete)
    state: StateSpace | None
    num_states: int | None  # finite envs: the index in key "state"
    max_steps: int


def _render_pendulum(states: torch.Tensor) -> np.ndarray:
    return pendulum_frames(states[..., 0].cpu().numpy())


def _pendulum_state(env_cls) -> StateSpace:
    low, high = env_cls.state_bounds
    from_observation = CosSinToAngle() if env_cls.obs_dim == 3 else nn.Identity()
    return StateSpace(
        low,
        high,
        (0,),
        ("theta", "thetadot"),
        from_observation,
        env_cls.observation_from_state,
        _render_pendulum,
    )


STATE_SPACES: dict[str, Callable[[], StateSpace]] = {
    "pendulum": lambda: _pendulum_state(TorchPendulumEnv),
    "gym_pendulum": lambda: _pendulum_state(TorchPendulumEnv),
    "dc_motor_pendulum": lambda: _pendulum_state(DCMotorPendulumEnv),
}

DEFAULT_MAX_STEPS = 1000


def _accepts(factory, name: str) -> bool:
    try:
        return name in inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False


def build_env(
    cfg_env, *, num_envs: int | None = None, seed: int | None = None, device: str = "cpu"
) -> TransformedEnv:
    """The env of ``cfg.env`` with ``num_envs`` copies, its action an index into a grid of M actions."""
    if cfg_env.name not in ENVIRONMENTS:
        raise ConfigError(f"env.name={cfg_env.name!r} is unknown; available: {sorted(ENVIRONMENTS)}")
    num_envs = int(cfg_env.num_envs if num_envs is None else num_envs)
    if num_envs < 1:
        raise ConfigError(f"env.num_envs must be >= 1, got {num_envs}")
    factory = ENVIRONMENTS[cfg_env.name]
    kwargs = dict(cfg_env.kwargs or {})
    step_limit = None
    if cfg_env.max_steps is not None:
        if _accepts(factory, "max_steps"):
            kwargs["max_steps"] = int(cfg_env.max_steps)
        else:
            step_limit = int(cfg_env.max_steps)
    try:
        base = make_env(cfg_env.name, batch_size=num_envs, seed=seed, **kwargs)
    except TypeError as error:
        raise ConfigError(f"env.kwargs={kwargs} do not fit env {cfg_env.name!r}: {error}") from None
    env = TransformedEnv(base)
    if (
        any(spec.dtype == torch.float64 for spec in base.full_observation_spec.values(True, True))
        or base.full_reward_spec["reward"].dtype == torch.float64
    ):
        env.append_transform(DoubleToFloat())
    if step_limit is not None:
        env.append_transform(StepCounter(max_steps=step_limit))
    action_spec = base.full_action_spec_unbatched["action"]
    if isinstance(action_spec, Bounded) and action_spec.dtype.is_floating_point:
        env.append_transform(ActionGrid(cfg_env.num_actions))
    return env.to(device)


def env_info(cfg_env, env: TransformedEnv) -> EnvInfo:
    """Reads the specs of a built env (see :func:`build_env`)."""
    grid = next((t for t in env.transform if isinstance(t, ActionGrid)), None)
    action_spec = env.full_action_spec_unbatched["action"]
    num_actions = grid.num_actions if grid is not None else int(action_spec.space.n)
    if grid is not None:
        _ = env.full_action_spec
    obs_spec = env.full_observation_spec_unbatched["observation"]
    low = high = None
    if isinstance(obs_spec, Bounded):
        low, high = obs_spec.space.low.float(), obs_spec.space.high.float()
    base = env.base_env
    num_states = None
    state = STATE_SPACES[cfg_env.name]() if cfg_env.name in STATE_SPACES else None
    if hasattr(base, "mdp"):
        num_states = base.mdp.num_states
        observations = base.observations
        pad = 0.5 * torch.ones(observations.shape[-1])
        state = StateSpace(
            observations.min(0).values - pad,
            observations.max(0).values + pad,
            (),
            tuple(f"x{i}" for i in range(observations.shape[-1])),
            nn.Identity(),
            None,
        )
    max_steps = cfg_env.max_steps or getattr(base, "max_steps", None)
    if max_steps is None and cfg_env.name == "gym_pendulum":
        max_steps = 200
    return EnvInfo(
        name=cfg_env.name,
        num_actions=num_actions,
        observation_dim=obs_spec.shape[-1] if obs_spec.shape else 1,
        observation_low=low,
        observation_high=high,
        action_values=None if grid is None else grid.grid.clone(),
        state=state,
        num_states=num_states,
        max_steps=int(max_steps or DEFAULT_MAX_STEPS),
    )


def _head(cfg, features: FeatureMap, num_actions: int) -> LinearQ:
    return LinearQ(
        features,
        num_actions,
        init=cfg.init,
        init_low=cfg.init_low,
        init_high=cfg.init_high,
        init_std=cfg.init_std,
    )


def _mlp_features(cfg, info: EnvInfo, output: str | None = None, temperature: float = 1.0) -> FeatureMap:
    trunk = MLPFeatures(
        info.observation_dim,
        hidden=list(cfg.hidden),
        activation=cfg.activation,
        output=output,
        temperature=temperature,
    )
    if info.observation_low is None or not torch.isfinite(info.observation_high - info.observation_low).all():
        return trunk
    return OnInput(trunk, ScaleToUnitBox(info.observation_low, info.observation_high), info.observation_dim)


def _state_features(base_factory, info: EnvInfo, approximator: str) -> FeatureMap:
    if info.state is None:
        raise ConfigError(
            f"approximator={approximator!r} needs a bounded physical state; env {info.name!r} has none "
            f"(envs with one: {sorted(STATE_SPACES)} and the finite envs)"
        )
    space = info.state
    return OnInput(base_factory(space), space.from_observation, info.observation_dim)


def _per_dim(values, dims: int, key: str) -> list[int]:
    values = [int(v) for v in values]
    if len(values) == 1:
        values = values * dims
    if len(values) != dims:
        raise ConfigError(
            f"approximator.{key} needs 1 or {dims} entries (one per state dimension), got {values}"
        )
    return values


def _mlp(cfg, info):
    return _head(cfg, _mlp_features(cfg, info), info.num_actions), "observation"


def _averaging_mlp(cfg, info):
    check_choice(cfg.output, "approximator.output", ("softmax", "normalized_relu"))
    features = _mlp_features(cfg, info, output=cfg.output, temperature=cfg.temperature)
    return _head(cfg, features, info.num_actions), "observation"


def _rbf(cfg, info):
    def make(space):
        dims = space.low.numel()
        width = None if cfg.width is None else check_positive(cfg.width, "approximator.width")
        return RBFGrid(
            space.low,
            space.high,
            _per_dim(cfg.num_centers, dims, "num_centers"),
            width=width,
            periodic=space.periodic,
            normalized=cfg.normalized,
        )

    return _head(cfg, _state_features(make, info, "rbf"), info.num_actions), "observation"


def _fuzzy(cfg, info):
    def make(space):
        return FuzzyGrid(space.low, space.high, _per_dim(cfg.num_points, space.low.numel(), "num_points"))

    return _head(cfg, _state_features(make, info, "fuzzy"), info.num_actions), "observation"


def _cmac(cfg, info):
    def make(space):
        return TileCoding(
            space.low, space.high, _per_dim(cfg.tiles, space.low.numel(), "tiles"), int(cfg.tilings)
        )

    return _head(cfg, _state_features(make, info, "cmac"), info.num_actions), "observation"


def _one_hot(cfg, info):
    if info.num_states is None:
        raise ConfigError(f"approximator='one_hot' needs a finite env; {info.name!r} is not one")
    return _head(cfg, OneHot(info.num_states), info.num_actions), "state"


APPROXIMATORS: dict[str, Callable] = {
    "mlp": _mlp,
    "averaging_mlp": _averaging_mlp,
    "rbf": _rbf,
    "fuzzy": _fuzzy,
    "cmac": _cmac,
    "one_hot": _one_hot,
}


def build_value_network(cfg_approximator, info: EnvInfo) -> TensorDictModule:
    """``TensorDictModule(LinearQ(...), in_keys=[key], out_keys=["action_value"])`` for any approximator."""
    name = cfg_approximator.name
    if name not in APPROXIMATORS:
        raise ConfigError(f"approximator.name={name!r} is unknown; available: {sorted(APPROXIMATORS)}")
    head, in_key = APPROXIMATORS[name](cfg_approximator, info)
    return TensorDictModule(head, in_keys=[in_key], out_keys=["action_value"])


def build_greedy_policy(value_network: TensorDictModule) -> TensorDictSequential:
    """h(x) = argmax_u Q(x, u) (deck 000 slide 36), writing ``action`` (an index)."""
    return TensorDictSequential(value_network, QValueModule(action_space="categorical"))


def build_exploration(cfg_exploration, num_actions: int) -> EpsilonGreedy:
    schedule = EpsilonSchedule(
        cfg_exploration.schedule,
        float(cfg_exploration.start),
        float(cfg_exploration.end),
        int(cfg_exploration.steps),
    )
    return EpsilonGreedy(num_actions, schedule)


TARGET_UPDATES = ("hard", "soft", "none")
OPTIMIZERS = ("adam", "sgd")
SAMPLERS = ("uniform", "prioritized")


def build_loss(cfg_algo, value_network: TensorDictModule) -> ApproxQLoss:
    check_choice(cfg_algo.name, "algo.name", ("approx_q",))
    check_choice(cfg_algo["update"], "algo.update", UPDATES)
    check_choice(cfg_algo.target, "algo.target", TARGETS)
    check_choice(cfg_algo.trunk, "algo.trunk", TRUNK_MODES)
    check_choice(cfg_algo.loss_function, "algo.loss_function", LOSS_FUNCTIONS)
    check_choice(cfg_algo.target_update, "algo.target_update", TARGET_UPDATES)
    check_choice(cfg_algo.reduction, "algo.reduction", REDUCTIONS)
    if cfg_algo.double_q and cfg_algo.target_update == "none":
        raise ConfigError("algo.double_q=true needs a target network: algo.target_update=hard or soft")
    return ApproxQLoss(
        value_network,
        gamma=cfg_algo.gamma,
        update=cfg_algo["update"],  # DictConfig.update is a method
        target=cfg_algo.target,
        delay_value=cfg_algo.target_update != "none",
        double_q=cfg_algo.double_q,
        trunk=cfg_algo.trunk,
        loss_function=cfg_algo.loss_function,
        reduction=cfg_algo.reduction,
    )


def build_target_updater(cfg_algo, loss: ApproxQLoss) -> HardUpdate | SoftUpdate | None:
    """Hard copy every ``target_period`` updates, or Polyak averaging with ``tau``; None without a target."""
    check_choice(cfg_algo.target_update, "algo.target_update", TARGET_UPDATES)
    if cfg_algo.target_update == "hard":
        if int(cfg_algo.target_period) < 1:
            raise ConfigError(f"algo.target_period must be >= 1, got {cfg_algo.target_period}")
        return HardUpdate(loss, value_network_update_interval=int(cfg_algo.target_period))
    if cfg_algo.target_update == "soft":
        tau = float(cfg_algo.tau)
        if not 0.0 < tau <= 1.0:
            raise ConfigError(f"algo.tau must be in (0, 1], got {cfg_algo.tau}")
        return SoftUpdate(loss, tau=tau)
    return None


class HeadTrunkOptimizer:
    """Two optimizers stepped as one: one for the head theta, one for the trunk (``algo.head_*``).

    The averaging rule needs plain SGD on the head (Adam's per-coordinate scaling breaks the
    convex-combination step theta <- theta + alpha w (y - theta)), while the trunk trains best with
    Adam. Exposes the ``Optimizer`` methods the loop and checkpoints use.
    """

    def __init__(self, head: torch.optim.Optimizer, trunk: torch.optim.Optimizer | None):
        self.optimizers = [head] if trunk is None else [head, trunk]

    @property
    def param_groups(self) -> list[dict]:
        return [group for optimizer in self.optimizers for group in optimizer.param_groups]

    def zero_grad(self, set_to_none: bool = True) -> None:
        for optimizer in self.optimizers:
            optimizer.zero_grad(set_to_none=set_to_none)

    def step(self) -> None:
        for optimizer in self.optimizers:
            optimizer.step()

    def state_dict(self) -> dict:
        return {"optimizers": [optimizer.state_dict() for optimizer in self.optimizers]}

    def load_state_dict(self, state: dict) -> None:
        for optimizer, optimizer_state in zip(self.optimizers, state["optimizers"], strict=True):
            optimizer.load_state_dict(optimizer_state)


def _make_optimizer(name: str, parameters, lr: float) -> torch.optim.Optimizer:
    return torch.optim.Adam(parameters, lr=lr) if name == "adam" else torch.optim.SGD(parameters, lr=lr)


def build_optimizer(cfg_algo, loss: ApproxQLoss) -> torch.optim.Optimizer | HeadTrunkOptimizer:
    """One ``algo.optimizer`` at ``algo.lr``; with ``algo.head_optimizer`` / ``algo.head_lr`` set, the
    head theta gets its own optimizer and learning rate (:class:`HeadTrunkOptimizer`)."""
    check_choice(cfg_algo.optimizer, "algo.optimizer", OPTIMIZERS)
    lr = check_positive(cfg_algo.lr, "algo.lr")
    head_name, head_lr = cfg_algo.get("head_optimizer"), cfg_algo.get("head_lr")
    if head_name is None and head_lr is None:
        return _make_optimizer(cfg_algo.optimizer, list(loss.parameters()), lr)
    head_name = cfg_algo.optimizer if head_name is None else head_name
    check_choice(head_name, "algo.head_optimizer", OPTIMIZERS)
    head_lr = lr if head_lr is None else check_positive(head_lr, "algo.head_lr")
    head, trunk = [], []
    for name, parameter in loss.named_parameters():
        (trunk if "features" in name.split(".") else head).append(parameter)
    return HeadTrunkOptimizer(
        _make_optimizer(head_name, head, head_lr),
        _make_optimizer(cfg_algo.optimizer, trunk, lr) if trunk else None,
    )


def build_replay_buffer(cfg_algo, device: str = "cpu") -> ReplayBuffer:
    """Uniform experience replay (deck 000 slide 44): ``buffer_size`` transitions, ``batch_size`` per sample."""
    check_choice(cfg_algo.sampler, "algo.sampler", SAMPLERS)
    if cfg_algo.sampler == "prioritized":
        raise ConfigError(
            "algo.sampler='prioritized' is unavailable: TorchRL's PrioritizedSampler needs its compiled "
            "extension, which does not load on this torch build; use algo.sampler=uniform"
        )
    if int(cfg_algo.buffer_size) < int(cfg_algo.batch_size) or int(cfg_algo.batch_size) < 1:
        raise ConfigError(
            f"algo.buffer_size ({cfg_algo.buffer_size}) must be >= algo.batch_size ({cfg_algo.batch_size}) >= 1"
        )
    return ReplayBuffer(
        storage=LazyTensorStorage(int(cfg_algo.buffer_size), device=device),
        sampler=RandomSampler(),
        batch_size=int(cfg_algo.batch_size),
    )


def parameter_norm(module: nn.Module) -> float:
    """||theta||_2 over all trainable parameters (grows without bound when the update diverges)."""
    total = sum(float(p.detach().pow(2).sum()) for p in module.parameters() if p.requires_grad)
    return math.sqrt(total)


__all__ = [
    "APPROXIMATORS",
    "EnvInfo",
    "HeadTrunkOptimizer",
    "STATE_SPACES",
    "StateSpace",
    "build_env",
    "build_exploration",
    "build_greedy_policy",
    "build_loss",
    "build_optimizer",
    "build_replay_buffer",
    "build_target_updater",
    "build_value_network",
    "env_info",
    "parameter_norm",
]
