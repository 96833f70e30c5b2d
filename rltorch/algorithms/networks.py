"""The networks an algorithm is made of, from config: linear heads on any approximator's features.

Q(x, .) (:func:`build_q_network`), V(x) (:func:`build_state_value`), Q(x, u) on [state, action]
(:func:`build_state_action_value`) and the policy h(x) (:func:`build_actor`), read through the
:class:`NetworkInput` z = norm([observation, goal]) where the env is goal-conditioned or the inputs
are normalised. No builder knows which approximator it wraps; unknown names raise
:class:`~rltorch.errors.ConfigError` listing the known ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn

from rltorch.approximators import (
    FeatureMap,
    FuzzyGrid,
    LinearPolicy,
    LinearQ,
    LinearV,
    MLPFeatures,
    OneHot,
    OnInput,
    PrototypeFeatures,
    RBFGrid,
    TileCoding,
)
from rltorch.approximators.normalizer import RunningNorm
from rltorch.choices import AVERAGING_OUTPUTS
from rltorch.envs import envs_declaring
from rltorch.envs.spec import ACHIEVED_GOAL, DESIRED_GOAL, EnvInfo
from rltorch.errors import ConfigError, check_choice, check_positive


class ScaleToUnitBox(nn.Module):
    """x -> 2 (x - low) / (high - low) - 1, so a box [low, high] maps to [-1, 1]^d."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor):
        super().__init__()
        self.register_buffer("low", low.float())
        self.register_buffer("scale", 2.0 / (high - low).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x.to(self.low.dtype) - self.low) * self.scale - 1.0


NETWORK_INPUT = "network_input"


class NetworkInput(TensorDictModuleBase):
    """z = norm([observation, desired_goal]) -> ``network_input``: what the networks read when the env is
    goal-conditioned or ``algo.input_norm`` is on.

    The goal is joined here, inside the model and after sampling, never by an env or buffer
    transform: hindsight replay rewrites ``desired_goal`` in sampled transitions, and z must follow.
    ``norm`` is a :class:`RunningNorm` (mean/std, clipped) or None; its statistics are updated by
    :meth:`update_stats` from collected data (observations, desired and achieved goals).
    """

    def __init__(self, keys: list[str], dim: int, norm: RunningNorm | None):
        super().__init__()
        self.keys = list(keys)
        self.in_keys = list(keys)
        self.out_keys = [NETWORK_INPUT]
        self.norm = norm
        self.dim = int(dim)

    def inputs(self, tensordict: TensorDictBase) -> torch.Tensor:
        return torch.cat([tensordict.get(key) for key in self.keys], -1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = self.inputs(tensordict)
        tensordict.set(NETWORK_INPUT, z if self.norm is None else self.norm(z))
        return tensordict

    def prepare(self, data: TensorDictBase) -> TensorDictBase:
        """Writes z for x and x' (``("next", ...)``) of a batch of transitions."""
        self(data)
        if "next" in data:
            self(data.get("next"))
        return data

    @torch.no_grad()
    def update_stats(self, batch: TensorDictBase) -> None:
        if self.norm is None:
            return
        rows = [self.inputs(batch)]
        if DESIRED_GOAL in self.keys and ("next", ACHIEVED_GOAL) in batch.keys(True):
            # the relabelled goals hindsight replay will show the networks are achieved goals
            rows.append(torch.cat([batch.get("observation"), batch.get(("next", ACHIEVED_GOAL))], -1))
        self.norm.update(torch.cat([row.reshape(-1, self.dim) for row in rows]))


def build_network_input(cfg_algo, info: EnvInfo) -> tuple[NetworkInput | None, EnvInfo]:
    """The :class:`NetworkInput` of an algorithm (None when the networks read the observation itself),
    and the :class:`EnvInfo` its networks are built from."""
    normalize = bool(cfg_algo.get("input_norm", False))
    if not info.goal_dim and not normalize:
        return None, info
    if info.observation_key != "observation" or info.num_states is not None:
        raise ConfigError(f"algo.input_norm needs a vector observation; env {info.name!r} has a finite state")
    keys = ["observation", DESIRED_GOAL] if info.goal_dim else ["observation"]
    dim = info.observation_dim + info.goal_dim
    norm = (
        RunningNorm(dim, clip=check_positive(cfg_algo.get("input_clip", 5.0), "algo.input_clip"))
        if normalize
        else None
    )
    view = replace(
        info,
        observation_dim=dim,
        observation_low=None,
        observation_high=None,
        state=None,
        observation_key=NETWORK_INPUT,
    )
    return NetworkInput(keys, dim, norm), view


class TensorModule(TensorDictModule):
    """A ``TensorDictModule`` whose plain-tensor outputs are written directly.

    tensordict 0.14's ``TensorDictModule`` passes every output through ``TensorDict.from_any``,
    which runs ``importlib.util.find_spec("pandas")`` (a search of ``sys.path`` when pandas is not
    imported) on every forward; measured at about 0.15 ms per call here, several per update.
    """

    def _write_to_tensordict(self, tensordict, tensors, tensordict_out=None, out_keys=None):
        if not all(isinstance(tensor, torch.Tensor) for tensor in tensors):
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        out_keys = self.out_keys_source if out_keys is None else out_keys
        if len(tensors) != len(out_keys):
            raise RuntimeError(f"{len(tensors)} outputs for out_keys {out_keys}")
        if tensordict_out is None:
            tensordict_out = (
                tensordict
                if self.inplace is True
                else (tensordict.empty() if self.inplace == "empty" else TensorDict())
            )
        for key, tensor in zip(out_keys, tensors):
            if key != "_":
                tensordict_out.set(key, tensor)
        return tensordict_out


def head_init(cfg) -> dict:
    """The head-initialisation keys every approximator schema carries."""
    return {"init": cfg.init, "init_low": cfg.init_low, "init_high": cfg.init_high, "init_std": cfg.init_std}


class StateAction(nn.Module):
    """[obs, u] -> [g(obs), u]: the input of a Q(x, u) critic, the observation read through g."""

    def __init__(self, from_observation: nn.Module, observation_dim: int):
        super().__init__()
        self.from_observation = from_observation
        self.observation_dim = int(observation_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        obs, action = x[..., : self.observation_dim], x[..., self.observation_dim :]
        return torch.cat([self.from_observation(obs), action.to(obs.dtype)], -1)


@dataclass
class InputSpace:
    """What a feature map reads: the observation, optionally followed by the action (Q(x, u) critics)."""

    info: EnvInfo
    with_action: bool = False

    @property
    def dim(self) -> int:
        return self.info.observation_dim + (self.info.action_dim if self.with_action else 0)

    def observation_box(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Bounds of the network input (observation [, action]); None when unbounded."""
        info = self.info
        if (
            info.observation_low is None
            or not torch.isfinite(info.observation_high - info.observation_low).all()
        ):
            return None
        low, high = info.observation_low, info.observation_high
        if self.with_action:
            low, high = torch.cat([low, info.action_low]), torch.cat([high, info.action_high])
        return low, high

    def state_box(self, approximator: str) -> tuple[torch.Tensor, torch.Tensor, tuple[int, ...], nn.Module]:
        """The physical state box [+ action box], its periodic dims and the input transform."""
        info = self.info
        if info.observation_key == NETWORK_INPUT:
            raise ConfigError(
                f"approximator={approximator!r} reads the physical state, so it cannot read goal-conditioned "
                f"or normalised inputs (env {info.name!r}, algo.input_norm): use approximator=mlp"
            )
        if info.state is None:
            raise ConfigError(
                f"approximator={approximator!r} needs a bounded physical state; env {info.name!r} has none "
                f"(envs with one: {list(envs_declaring('state'))})"
            )
        space = info.state
        if not self.with_action:
            return space.low, space.high, space.periodic, space.from_observation
        low = torch.cat([space.low.float(), info.action_low])
        high = torch.cat([space.high.float(), info.action_high])
        return low, high, space.periodic, StateAction(space.from_observation, info.observation_dim)


def _mlp_trunk(cfg, space: InputSpace, output: str | None = None, temperature: float = 1.0) -> FeatureMap:
    trunk = MLPFeatures(
        space.dim, hidden=list(cfg.hidden), activation=cfg.activation, output=output, temperature=temperature
    )
    box = space.observation_box()
    if box is None:
        return trunk
    return OnInput(trunk, ScaleToUnitBox(*box), space.dim)


def _grid_features(make, space: InputSpace, cfg) -> FeatureMap:
    """A grid over the state box (or ``approximator.state_low/state_high``), read through the
    observation -> state transform."""
    low, high, periodic, transform = space.state_box(cfg.name)
    for key, given in (("state_low", cfg.get("state_low")), ("state_high", cfg.get("state_high"))):
        if given is None:
            continue
        values = torch.as_tensor([float(v) for v in given], dtype=low.dtype)
        if values.numel() != low.numel():
            raise ConfigError(
                f"approximator.{key} needs {low.numel()} entries (one per grid input dimension), got {list(given)}"
            )
        low, high = (values, high) if key == "state_low" else (low, values)
    if not bool((low < high).all()):
        raise ConfigError(
            f"approximator.state_low {low.tolist()} must be below approximator.state_high {high.tolist()} "
            f"in every dimension"
        )
    return OnInput(make(low, high, periodic), transform, space.dim)


def _per_dim(values, dims: int, key: str) -> list[int]:
    values = [int(v) for v in values]
    if len(values) == 1:
        values = values * dims
    if len(values) != dims:
        raise ConfigError(
            f"approximator.{key} needs 1 or {dims} entries (one per input dimension), got {values}"
        )
    return values


def _mlp(cfg, space):
    return _mlp_trunk(cfg, space)


def _averaging_mlp(cfg, space):
    check_choice(cfg.output, "approximator.output", AVERAGING_OUTPUTS)
    return _mlp_trunk(cfg, space, output=cfg.output, temperature=cfg.temperature)


def _prototype_rbf(cfg, space):
    """A normalised RBF network on a learned embedding of the observation scaled to [-1, 1]."""
    for key, low in (("num_prototypes", 2), ("embedding_dim", 1)):
        if int(cfg[key]) < low:
            raise ConfigError(f"approximator.{key} must be >= {low}, got {cfg[key]}")
    trunk = PrototypeFeatures(
        space.dim,
        num_prototypes=int(cfg.num_prototypes),
        hidden=list(cfg.hidden),
        embedding_dim=int(cfg.embedding_dim),
        activation=cfg.activation,
        width=check_positive(cfg.width, "approximator.width"),
        temperature=check_positive(cfg.temperature, "approximator.temperature"),
        top_k=int(cfg.top_k),
        temperature_end=None
        if cfg.temperature_end is None
        else check_positive(cfg.temperature_end, "approximator.temperature_end"),
        temperature_updates=int(cfg.temperature_updates),
        trunk_updates=int(cfg.trunk_updates),
        load_balance=float(cfg.load_balance),
        bounded=bool(cfg.bounded),
    )
    box = space.observation_box()
    return trunk if box is None else OnInput(trunk, ScaleToUnitBox(*box), space.dim)


def _rbf(cfg, space):
    def make(low, high, periodic):
        width = None if cfg.width is None else check_positive(cfg.width, "approximator.width")
        return RBFGrid(
            low,
            high,
            _per_dim(cfg.num_centers, low.numel(), "num_centers"),
            width=width,
            periodic=periodic,
            normalized=cfg.normalized,
        )

    return _grid_features(make, space, cfg)


def _fuzzy(cfg, space):
    def make(low, high, periodic):
        powers = [float(v) for v in cfg.get("core_power", [1.0])]
        if len(powers) == 1:
            powers = powers * low.numel()
        if len(powers) != low.numel():
            raise ConfigError(
                f"approximator.core_power needs 1 or {low.numel()} entries (one per input dimension), got {powers}"
            )
        return FuzzyGrid(low, high, _per_dim(cfg.num_points, low.numel(), "num_points"), powers)

    return _grid_features(make, space, cfg)


def _cmac(cfg, space):
    def make(low, high, periodic):
        return TileCoding(low, high, _per_dim(cfg.tiles, low.numel(), "tiles"), int(cfg.tilings))

    return _grid_features(make, space, cfg)


def _one_hot(cfg, space):
    info = space.info
    if info.num_states is None:
        raise ConfigError(f"approximator='one_hot' needs a finite env; {info.name!r} is not one")
    if space.with_action:
        raise ConfigError("approximator='one_hot' cannot read [state, action]: use it for Q(x, .) or V(x)")
    return OneHot(info.num_states)


APPROXIMATORS: dict[str, Callable] = {
    "mlp": _mlp,
    "averaging_mlp": _averaging_mlp,
    "prototype_rbf": _prototype_rbf,
    "rbf": _rbf,
    "fuzzy": _fuzzy,
    "cmac": _cmac,
    "one_hot": _one_hot,
}


def build_features(cfg_approximator, info: EnvInfo, *, with_action: bool = False) -> tuple[FeatureMap, str]:
    """phi for any approximator of the config, and the tensordict key it reads (observation or state)."""
    name = cfg_approximator.name
    if name not in APPROXIMATORS:
        raise ConfigError(f"approximator.name={name!r} is unknown; available: {sorted(APPROXIMATORS)}")
    features = APPROXIMATORS[name](cfg_approximator, InputSpace(info, with_action))
    return features, "state" if name == "one_hot" else info.observation_key


def build_q_network(cfg_approximator, info: EnvInfo) -> TensorDictModule:
    """Q(x, u_j) = phi(x)^T theta_j for the M discrete actions: ``action_value`` (deck 000 slide 40)."""
    features, in_key = build_features(cfg_approximator, info)
    head = LinearQ(features, info.num_actions, **head_init(cfg_approximator))
    return TensorModule(head, in_keys=[in_key], out_keys=["action_value"])


def build_state_value(cfg_approximator, info: EnvInfo) -> TensorDictModule:
    """The critic V(x; theta) = phi(x)^T theta: ``state_value`` (deck 000 slide 48)."""
    features, in_key = build_features(cfg_approximator, info)
    return TensorModule(LinearV(features, **head_init(cfg_approximator)), [in_key], ["state_value"])


class StateActionValue(nn.Module):
    """Q(x, u) = phi([x, u])^T theta: a linear head on features of the observation and the action."""

    def __init__(self, head: LinearV):
        super().__init__()
        self.head = head

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([observation, action.to(observation.dtype)], -1))


def build_state_action_value(cfg_approximator, info: EnvInfo) -> TensorDictModule:
    """The replay form's critic Q(x, u): ``state_action_value`` from (observation, action)."""
    features, in_key = build_features(cfg_approximator, info, with_action=True)
    head = LinearV(features, **head_init(cfg_approximator))
    return TensorModule(StateActionValue(head), [in_key, "action"], ["state_action_value"])


def build_actor(
    cfg_approximator, info: EnvInfo, *, squash: str = "clip", odd: bool = False
) -> TensorDictModule:
    """The actor h(x; vartheta) = phi(x)^T vartheta inside the action bounds, writing ``action``
    (``odd``: h(-x) = -h(x), on the env's own observation only)."""
    if info.action_low is None:
        raise ConfigError(f"an actor needs a continuous action space; env {info.name!r} has none")
    features, in_key = build_features(cfg_approximator, info)
    if odd and in_key != "observation":
        raise ConfigError(
            f"algo.actor_odd mirrors the env's observation; this actor reads {in_key!r} "
            f"(a goal-conditioned or normalised input): drop algo.actor_odd or algo.input_norm"
        )
    head = LinearPolicy(
        features, info.action_low, info.action_high, squash=squash, odd=odd, **head_init(cfg_approximator)
    )
    return TensorModule(head, in_keys=[in_key], out_keys=["action"])


def parameter_norm(module: nn.Module) -> float:
    """||theta||_2 over all trainable parameters (grows without bound when the update diverges)."""
    total = sum(float(p.detach().pow(2).sum()) for p in module.parameters() if p.requires_grad)
    return math.sqrt(total)
