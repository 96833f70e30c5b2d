"""Batched pure-torch pendulums: Gymnasium's Pendulum-v1 and the deck-000 DC-motor pendulum.

Both envs are stateless in TorchRL's sense: the physical state ``"state"`` = [theta, thetadot]
and the step counter ``"step_count"`` travel in the tensordict (they sit in the state spec and
in the observation spec), so ``_step`` is a pure function of its input and N copies step in
one tensor op. ``env.dynamics(state, action)`` is the bare physics, usable as an exact model
(declared with the state box in ``env.capabilities()``, :mod:`rltorch.envs.spec`).

Keys: ``"observation"``, ``"state"``, ``"step_count"`` [*B, 1] int64, ``"action"`` [*B, 1],
``"reward"`` [*B, 1], ``"done"`` / ``"terminated"`` / ``"truncated"`` [*B, 1] bool.
``terminated`` is always False; ``truncated`` (= ``done``) is set once ``step_count`` reaches
``max_steps``.

Resets honour the ``"_reset"`` mask. ``env.reset(td, set_state=True)`` starts the (masked)
copies from ``td["state"]`` instead of sampling. torchrl 0.14 also honours a carried state when
``set_state`` is left unspecified (with a FutureWarning), so a partial reset of a tensordict that
still holds the current states must pass ``set_state=False`` (``maybe_reset``, rollouts and
collectors already do).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Binary, Bounded, Composite, Unbounded

from rltorch.envs.batched import BatchedTorchEnv, _as_batch_size, _as_dtype, _as_max_steps
from rltorch.envs.spec import VIDEO_SIZE, EnvCapabilities, StateSpace
from rltorch.errors import ConfigError, check_finite_action, check_positive

__all__ = [
    "CosSinToAngle",
    "DCMotorPendulumEnv",
    "StateBounds",
    "TorchPendulumEnv",
    "angle_normalize",
    "render_pendulum",
]


class StateBounds(NamedTuple):
    """Box of the physical state (theta, thetadot): ``low, high = Env.state_bounds``."""

    low: torch.Tensor
    high: torch.Tensor


def angle_normalize(theta: torch.Tensor) -> torch.Tensor:
    """Wrap an angle to [-pi, pi): ((theta + pi) mod 2 pi) - pi, as Gymnasium does."""
    return torch.remainder(theta + math.pi, 2 * math.pi) - math.pi


class CosSinToAngle(nn.Module):
    """[cos th, sin th, thdot] -> [atan2(sin th, cos th), thdot]: the pendulum's physical state."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([torch.atan2(x[..., 1], x[..., 0]), x[..., 2]], -1)


def render_pendulum(states: torch.Tensor) -> np.ndarray:
    """States [T, 2] (theta, thetadot) -> frames [T, 3, H, W] uint8 of the rod, ``VIDEO_SIZE`` pixels a side."""
    from rltorch.plots import pendulum_frames

    return pendulum_frames(states[..., 0].cpu().numpy(), size=VIDEO_SIZE)


class _BatchedPendulum(BatchedTorchEnv):
    """Specs, partial resets, seeding and truncation shared by both pendulums."""

    _supports_set_state = True
    state_bounds: StateBounds
    max_action: float
    dt: float  # seconds per step
    obs_dim: int
    state_dim = 2  # (theta, thetadot)
    success_tolerance: tuple[float, float] | None = None  # is_success: |theta| < a and |thetadot| < b

    def __init__(self, batch_size, *, max_steps, dtype, device, seed):
        super().__init__(device=device, batch_size=_as_batch_size(batch_size))
        self.max_steps = _as_max_steps(max_steps)
        self.dtype = _as_dtype(dtype)
        self._make_specs()
        self.rng = torch.Generator(device=self.device)
        self.set_seed(seed)

    @classmethod
    def state_space(cls) -> StateSpace:
        """The box ``state_bounds`` of (theta, thetadot), theta periodic; the observation maps back
        through :class:`CosSinToAngle` ([cos, sin, thetadot]) or is the state itself."""
        low, high = cls.state_bounds
        from_observation = CosSinToAngle() if cls.obs_dim == 3 else nn.Identity()
        return StateSpace(
            low,
            high,
            (0,),
            ("theta", "thetadot"),
            from_observation,
            cls.observation_from_state,
            render_pendulum,
        )

    def capabilities(self) -> EnvCapabilities:
        """The state box, the exact never-terminating model ``dynamics``, snapshots, dt and max_steps."""
        return EnvCapabilities(
            state=self.state_space(),
            dynamics=self.dynamics,
            can_snapshot=True,
            dt=float(self.dt),
            episode_steps=self.max_steps,
        )

    def _state_box(self):
        low, high = self.state_bounds
        return low.to(self.dtype), high.to(self.dtype)

    def _observation_box(self):
        raise NotImplementedError

    def _make_specs(self) -> None:
        shape = self.batch_size
        state_low, state_high = self._state_box()
        obs_low, obs_high = self._observation_box()

        def state_entries():
            return {
                "state": Bounded(
                    state_low.expand(*shape, 2),
                    state_high.expand(*shape, 2),
                    shape=(*shape, 2),
                    dtype=self.dtype,
                    device=self.device,
                ),
                "step_count": Unbounded(shape=(*shape, 1), dtype=torch.int64, device=self.device),
            }

        self.observation_spec = Composite(
            observation=Bounded(
                obs_low.expand(*shape, self.obs_dim),
                obs_high.expand(*shape, self.obs_dim),
                shape=(*shape, self.obs_dim),
                dtype=self.dtype,
                device=self.device,
            ),
            **state_entries(),
            shape=shape,
        )
        if self.success_tolerance is not None:
            self.observation_spec["is_success"] = Binary(
                n=1, shape=(*shape, 1), dtype=torch.bool, device=self.device
            )
        self.state_spec = Composite(**state_entries(), shape=shape)
        self._set_control_specs(self.max_action)

    def _uniform(self, high: torch.Tensor) -> torch.Tensor:
        """Samples U[-high, high) per copy with the env's generator."""
        sample = torch.rand(
            (*self.batch_size, high.numel()),
            generator=self.rng,
            device=self.device,
            dtype=self.dtype,
        )
        return (2.0 * sample - 1.0) * high.to(device=self.device, dtype=self.dtype)

    def _initial_state(self) -> torch.Tensor:
        raise NotImplementedError

    @staticmethod
    def observation_from_state(state: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def dynamics(self, state: torch.Tensor, action: torch.Tensor):
        raise NotImplementedError

    def _given_state(self, state: torch.Tensor) -> torch.Tensor:
        return torch.stack([angle_normalize(state[..., 0]), state[..., 1]], -1)

    def _success(self, state: torch.Tensor) -> dict[str, torch.Tensor]:
        """``is_success`` [..., 1] where the env has a target set (``success_tolerance``), else nothing."""
        if self.success_tolerance is None:
            return {}
        angle, speed = self.success_tolerance
        inside = (angle_normalize(state[..., 0]).abs() < angle) & (state[..., 1].abs() < speed)
        return {"is_success": inside.unsqueeze(-1)}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        state = self._reset_state(tensordict, kwargs.get("set_state"))
        return self._reset_output(
            tensordict, observation=self.observation_from_state(state), state=state, **self._success(state)
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = check_finite_action(tensordict.get("action"))
        state, reward = self.dynamics(tensordict.get("state"), action)
        return self._step_output(
            tensordict,
            observation=self.observation_from_state(state),
            state=state,
            reward=reward,
            **self._success(state),
        )


class TorchPendulumEnv(_BatchedPendulum):
    """Gymnasium's Pendulum-v1, batched in torch.

    u = clip(a, -2, 2); r = -(angle_normalize(th)^2 + 0.1 thdot^2 + 0.001 u^2);
    thdot' = clip(thdot + (3 g / (2 l) sin th + 3 / (m l^2) u) dt, -8, 8); th' = th + thdot' dt,
    with m = l = 1, dt = 0.05. Starts th ~ U[-pi, pi), thdot ~ U[-1, 1); truncates at max_steps.
    Observation [cos th, sin th, thdot]. The stored th is wrapped to [-pi, pi) (Gymnasium keeps it
    unwrapped; observations and rewards are 2 pi-periodic in th, so nothing else changes).
    ``dtype=torch.float64`` matches Gymnasium's float64 physics to round-off.
    """

    max_action = 2.0
    max_speed = 8.0
    dt = 0.05
    m = 1.0
    l = 1.0
    obs_dim = 3
    state_bounds = StateBounds(torch.tensor([-math.pi, -8.0]), torch.tensor([math.pi, 8.0]))
    reset_high = torch.tensor([math.pi, 1.0])

    def __init__(
        self,
        batch_size=(),
        *,
        max_steps: int = 200,
        g: float = 10.0,
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        self.g = float(g)
        if not math.isfinite(self.g):
            raise ConfigError(f"g must be a finite number, got {g!r}")
        super().__init__(batch_size, max_steps=max_steps, dtype=dtype, device=device, seed=seed)

    def _observation_box(self):
        high = torch.tensor([1.0, 1.0, self.max_speed], dtype=self.dtype)
        return -high, high

    def _initial_state(self) -> torch.Tensor:
        return self._uniform(self.reset_high)

    @staticmethod
    def observation_from_state(state: torch.Tensor) -> torch.Tensor:
        """[..., 2] (theta, thetadot) -> [..., 3] (cos theta, sin theta, thetadot)."""
        theta, thetadot = state[..., 0], state[..., 1]
        return torch.stack([theta.cos(), theta.sin(), thetadot], dim=-1)

    def dynamics(self, state: torch.Tensor, action: torch.Tensor):
        """One Pendulum-v1 step for any batch: ([..., 2], [..., 1]) -> (state', reward [..., 1])."""
        th, thdot = state[..., 0], state[..., 1]
        u = action[..., 0].clamp(-self.max_action, self.max_action)
        costs = angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * u**2
        gain = 3 * self.g / (2 * self.l)
        inv_inertia = 3.0 / (self.m * self.l**2)
        new_thdot = thdot + (gain * th.sin() + inv_inertia * u) * self.dt
        new_thdot = new_thdot.clamp(-self.max_speed, self.max_speed)
        new_th = angle_normalize(th + new_thdot * self.dt)
        return torch.stack([new_th, new_thdot], dim=-1), (-costs).unsqueeze(-1)


def _start_spread(spread, random_start: bool) -> torch.Tensor | None:
    if spread is None:
        return None
    values = list(spread) if isinstance(spread, Sequence) and not isinstance(spread, str) else None
    if (
        values is None
        or len(values) != 2
        or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < math.inf for v in values
        )
    ):
        raise ConfigError(
            f"start_spread must be two finite numbers >= 0 (theta and thetadot half-widths), got {spread!r}"
        )
    if random_start:
        raise ConfigError(
            "start_spread and random_start=True exclude each other: choose one start distribution"
        )
    return torch.tensor([float(v) for v in values])


def _success_tolerance(tolerance) -> tuple[float, float]:
    values = list(tolerance) if isinstance(tolerance, Sequence) and not isinstance(tolerance, str) else None
    if (
        values is None
        or len(values) != 2
        or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < math.inf for v in values
        )
    ):
        raise ConfigError(
            f"success_tolerance must be two finite numbers > 0 (the |theta| and |thetadot| bounds of "
            f"is_success), got {tolerance!r}"
        )
    return float(values[0]), float(values[1])


class DCMotorPendulumEnv(_BatchedPendulum):
    """The DC-motor inverted pendulum of Busoniu's deck 000 (swing-up).

    J thetaddot = m g l sin(theta) - (b + K^2 / R) thetadot + (K / R) u, |u| <= 3 V, theta = 0
    upright. Each Ts = 0.005 s step holds u and integrates ``substeps`` RK4 steps of Ts /
    substeps (default one), then wraps theta to [-pi, pi) and clips thetadot to [-15 pi, 15 pi].
    Reward of the state before the step and the applied (clipped) action:
    r = -(5 theta^2 + 0.1 thetadot^2) - u^2; discount 0.98. Starts hanging down (-pi, 0), with
    ``start_spread`` = (a, b) at (pi + U(-a, a), U(-b, b)) (the swing-up benchmark's starts are
    (0.2, 1)), or with ``random_start`` at theta ~ U[-pi, pi), thetadot ~ U[-2 pi, 2 pi).
    Observation = state. ``is_success``: the swing-up's target set, |theta| < 0.1 rad and
    |thetadot| < 1 rad/s (``rltorch.planning.fuzzy.dc_motor_swing_up``); ``success_tolerance`` =
    (a, b) gives another one, |theta| < a and |thetadot| < b (a stricter set for choosing a policy
    leaves it a margin on the judge's).
    """

    m = 0.055
    l = 0.042
    J = 1.91e-4
    b = 3e-6
    K = 0.0536
    R = 9.5
    g = 9.81
    discount = 0.98
    max_speed = 15 * math.pi
    obs_dim = 2
    state_bounds = StateBounds(torch.tensor([-math.pi, -15 * math.pi]), torch.tensor([math.pi, 15 * math.pi]))
    random_start_high = torch.tensor([math.pi, 2 * math.pi])
    reward_weights = (5.0, 0.1, 1.0)
    success_tolerance = (0.1, 1.0)

    def __init__(
        self,
        batch_size=(),
        *,
        max_steps: int = 600,
        max_voltage: float = 3.0,
        dt: float = 0.005,
        substeps: int = 1,
        random_start: bool = False,
        start_spread: Sequence[float] | None = None,
        success_tolerance: Sequence[float] | None = None,
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        self.max_action = check_positive(max_voltage, "max_voltage")
        self.dt = check_positive(dt, "dt")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ConfigError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.substeps = int(substeps)
        if not isinstance(random_start, bool):
            raise ConfigError(f"random_start must be True or False, got {random_start!r}")
        self.random_start = random_start
        self.start_spread = _start_spread(start_spread, random_start)
        if success_tolerance is not None:
            self.success_tolerance = _success_tolerance(success_tolerance)
        super().__init__(batch_size, max_steps=max_steps, dtype=dtype, device=device, seed=seed)

    def _observation_box(self):
        return self._state_box()

    def _initial_state(self) -> torch.Tensor:
        if self.random_start:
            state = self._uniform(self.random_start_high)
            return torch.stack([angle_normalize(state[..., 0]), state[..., 1]], -1)
        if self.start_spread is not None:
            state = self._uniform(self.start_spread)
            return torch.stack([angle_normalize(math.pi + state[..., 0]), state[..., 1]], -1)
        state = torch.zeros((*self.batch_size, 2), dtype=self.dtype, device=self.device)
        state[..., 0] = -math.pi
        return state

    @staticmethod
    def observation_from_state(state: torch.Tensor) -> torch.Tensor:
        """[..., 2] (theta, thetadot) -> [..., 2] (theta wrapped to [-pi, pi), thetadot)."""
        return torch.stack([angle_normalize(state[..., 0]), state[..., 1]], dim=-1)

    def acceleration(self, theta: torch.Tensor, thetadot: torch.Tensor, u: torch.Tensor):
        """thetaddot = (m g l sin(theta) - (b + K^2 / R) thetadot + (K / R) u) / J."""
        gravity = self.m * self.g * self.l / self.J
        damping = (self.b + self.K**2 / self.R) / self.J
        gain = self.K / (self.R * self.J)
        return gravity * theta.sin() - damping * thetadot + gain * u

    def dynamics(self, state: torch.Tensor, action: torch.Tensor):
        """One Ts step for any batch: ([..., 2], [..., 1]) -> (state', reward [..., 1])."""
        theta, thetadot = state[..., 0], state[..., 1]
        u = action[..., 0].clamp(-self.max_action, self.max_action)
        q_theta, q_speed, r_u = self.reward_weights
        reward = -(q_theta * angle_normalize(theta) ** 2 + q_speed * thetadot**2) - r_u * u**2
        h = self.dt / self.substeps
        th, w = theta, thetadot
        for _ in range(self.substeps):
            a1 = self.acceleration(th, w, u)
            w1 = w + 0.5 * h * a1
            a2 = self.acceleration(th + 0.5 * h * w, w1, u)
            w2 = w + 0.5 * h * a2
            a3 = self.acceleration(th + 0.5 * h * w1, w2, u)
            w3 = w + h * a3
            a4 = self.acceleration(th + h * w2, w3, u)
            th = th + h / 6 * (w + 2 * w1 + 2 * w2 + w3)
            w = w + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        next_state = torch.stack([angle_normalize(th), w.clamp(-self.max_speed, self.max_speed)], dim=-1)
        return next_state, reward.unsqueeze(-1)
