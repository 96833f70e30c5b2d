"""Batched pure-torch cart-pole: Gymnasium's CartPole-v1 physics with a continuous, bounded force.

Stateless in TorchRL's sense, like the pendulums (:mod:`rltorch.envs.pendulum`): the physical
state ``"state"`` = [x, x_dot, theta, theta_dot] and ``"step_count"`` travel in the tensordict,
so ``_step`` is a pure function of its input and N copies step in one tensor op.
``env.dynamics(state, force)`` is the bare physics of any batch, usable as an exact model.

Keys: ``"observation"`` (= ``"state"``) [*B, 4], ``"step_count"`` [*B, 1] int64, ``"action"``
[*B, 1] (the force on the cart in N), ``"reward"`` [*B, 1], ``"done"`` / ``"terminated"`` /
``"truncated"`` [*B, 1] bool.

Resets honour the ``"_reset"`` mask; ``env.reset(td, set_state=True)`` starts the (masked)
copies from ``td["state"]``, and a partial reset of a tensordict that still holds the current
states must pass ``set_state=False`` (see the pendulum module's note on torchrl 0.14).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded

from rltorch.envs.batched import BatchedTorchEnv, _as_batch_size, _as_dtype, _as_max_steps
from rltorch.envs.spec import EnvCapabilities
from rltorch.errors import ConfigError, check_choice, check_finite_action, check_positive

__all__ = ["CartPoleEnv"]

_INTEGRATORS = ("euler", "semi_implicit_euler")


class CartPoleEnv(BatchedTorchEnv):
    """Gymnasium's CartPole-v1 (Barto, Sutton & Anderson 1983), batched in torch, force input.

    With F = clip(a, -force_max, force_max), M = m_c + m_p, h = m_p l (l is *half* the pole):

        temp = (F + h theta_dot^2 sin theta) / M
        theta_acc = (g sin theta - cos theta temp) / (l (4/3 - m_p cos^2 theta / M))
        x_acc = temp - h theta_acc cos theta / M

    and one explicit Euler step of tau (Gymnasium's default ``"euler"``: positions advance with
    the old velocities) or, with ``integrator="semi_implicit_euler"``, velocities first and
    positions with the new velocities. Constants are Gymnasium's: g = 9.8, m_c = 1.0, m_p = 0.1,
    l = 0.5, tau = 0.02 s, x_threshold = 2.4, theta_threshold = 12 deg = 12 * 2 pi / 360 rad.
    ``force_max`` defaults to Gymnasium's force_mag of 10 N: the actions -10 and +10 are exactly
    CartPole-v1's actions 0 and 1, and anything in between is a continuous push.

    Terminated once the new state has |x| > x_threshold or |theta| > theta_threshold (the
    angle is never wrapped, as in Gymnasium); truncated once ``step_count`` reaches ``max_steps``
    (500 as in CartPole-v1); done = terminated or truncated. Reward +1 for every step, the
    terminating one included (Gymnasium's default reward; Gymnasium gives 0 for steps taken after
    termination, which it calls undefined behaviour; here every step gives +1, so reset done
    copies, as collectors do). Starts uniform in [reset_low, reset_high) per coordinate, default
    [-0.05, 0.05)^4 as in Gymnasium; a bound is a number or four numbers, and the start box must
    lie inside the track and the angle limits, or every episode would start terminated.
    Observation = state, in ``dtype`` (float32, or float64 to match Gymnasium's float64 physics
    to round-off).
    """

    _supports_set_state = True

    gravity = 9.8
    masscart = 1.0
    masspole = 0.1
    length = 0.5  # half the pole's length
    tau = 0.02
    x_threshold = 2.4
    obs_dim = 4
    state_dim = 4  # (x, x_dot, theta, theta_dot)
    state_names = ("x", "x_dot", "theta", "theta_dot")

    def __init__(
        self,
        batch_size=(),
        *,
        max_steps: int = 500,
        force_max: float = 10.0,
        theta_threshold: float = 12 * 2 * math.pi / 360,
        reset_low=-0.05,
        reset_high=0.05,
        integrator: str = "euler",
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        self.force_max = check_positive(force_max, "force_max")
        if not math.isfinite(self.force_max):
            raise ConfigError(f"force_max must be a finite number > 0, got {force_max!r}")
        self.theta_threshold = check_positive(theta_threshold, "theta_threshold")
        self.integrator = check_choice(integrator, "integrator", _INTEGRATORS)
        self.reset_low, self.reset_high = self._reset_box(reset_low, reset_high)
        super().__init__(device=device, batch_size=_as_batch_size(batch_size))
        self.max_steps = _as_max_steps(max_steps)
        self.dtype = _as_dtype(dtype)
        self._make_specs()
        self.rng = torch.Generator(device=self.device)
        self.set_seed(seed)

    @property
    def total_mass(self) -> float:
        return self.masspole + self.masscart

    @property
    def polemass_length(self) -> float:
        return self.masspole * self.length

    def capabilities(self) -> EnvCapabilities:
        """The exact model ``dynamics`` with its terminal test, snapshots, ``max_steps``, the state's names
        (no state box: x and x_dot are unbounded)."""
        return EnvCapabilities(
            dynamics=self.dynamics,
            is_terminal=self.is_terminal,
            can_snapshot=True,
            episode_steps=self.max_steps,
            physical_state_names=self.state_names,
        )

    def _reset_box(self, reset_low, reset_high) -> tuple[torch.Tensor, torch.Tensor]:
        def as_bound(value, name):
            try:
                bound = torch.as_tensor(value, dtype=torch.float64).flatten()
            except (TypeError, ValueError, RuntimeError):
                raise ConfigError(f"{name} must be a number or 4 numbers, got {value!r}") from None
            if bound.numel() == 1:
                bound = bound.expand(self.obs_dim).clone()
            if bound.numel() != self.obs_dim or not torch.isfinite(bound).all():
                raise ConfigError(f"{name} must be a finite number or 4 finite numbers, got {value!r}")
            return bound

        low, high = as_bound(reset_low, "reset_low"), as_bound(reset_high, "reset_high")
        if (low > high).any():
            raise ConfigError(
                f"reset_low must be <= reset_high in every coordinate, got {low.tolist()} > {high.tolist()}"
            )
        for index, limit in ((0, self.x_threshold), (2, self.theta_threshold)):
            if low[index] < -limit or high[index] > limit:
                name = self.state_names[index]
                raise ConfigError(
                    f"reset_low / reset_high must keep {name} in [{-limit}, {limit}] (the "
                    f"{'track' if index == 0 else 'angle limit'}), got [{low[index].item()}, {high[index].item()}]"
                )
        return low, high

    def _make_specs(self) -> None:
        shape = self.batch_size

        def state_entries():
            return {
                "state": Unbounded(shape=(*shape, 4), dtype=self.dtype, device=self.device),
                "step_count": Unbounded(shape=(*shape, 1), dtype=torch.int64, device=self.device),
            }

        self.observation_spec = Composite(
            observation=Unbounded(shape=(*shape, self.obs_dim), dtype=self.dtype, device=self.device),
            **state_entries(),
            shape=shape,
        )
        self.state_spec = Composite(**state_entries(), shape=shape)
        self._set_control_specs(self.force_max)

    def _initial_state(self) -> torch.Tensor:
        """U[reset_low, reset_high) per copy and coordinate, from the env's generator."""
        sample = torch.rand(
            (*self.batch_size, self.obs_dim), generator=self.rng, device=self.device, dtype=self.dtype
        )
        low = self.reset_low.to(device=self.device, dtype=self.dtype)
        high = self.reset_high.to(device=self.device, dtype=self.dtype)
        return low + (high - low) * sample

    @staticmethod
    def observation_from_state(state: torch.Tensor) -> torch.Tensor:
        """The observation is the state [x, x_dot, theta, theta_dot]."""
        return state.clone()

    def is_terminal(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 4] -> [..., 1] bool: |x| > x_threshold or |theta| > theta_threshold."""
        out = (state[..., 0].abs() > self.x_threshold) | (state[..., 2].abs() > self.theta_threshold)
        return out.unsqueeze(-1)

    def dynamics(self, state: torch.Tensor, force: torch.Tensor):
        """One tau step for any batch: ([..., 4], [..., 1]) -> (state' [..., 4], reward [..., 1]).

        Written in Gymnasium's order of operations, so float64 agrees with it to round-off.
        """
        x, x_dot, theta, theta_dot = state.unbind(-1)
        f = force[..., 0].clamp(-self.force_max, self.force_max)
        costheta, sintheta = theta.cos(), theta.sin()
        temp = (f + self.polemass_length * theta_dot.square() * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * costheta.square() / self.total_mass)
        )
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        if self.integrator == "euler":
            x = x + self.tau * x_dot
            x_dot = x_dot + self.tau * xacc
            theta = theta + self.tau * theta_dot
            theta_dot = theta_dot + self.tau * thetaacc
        else:
            x_dot = x_dot + self.tau * xacc
            x = x + self.tau * x_dot
            theta_dot = theta_dot + self.tau * thetaacc
            theta = theta + self.tau * theta_dot
        next_state = torch.stack([x, x_dot, theta, theta_dot], dim=-1)
        return next_state, torch.ones_like(f).unsqueeze(-1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        state = self._reset_state(tensordict, kwargs.get("set_state"))
        return self._reset_output(tensordict, observation=self.observation_from_state(state), state=state)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        state, reward = self.dynamics(tensordict.get("state"), check_finite_action(tensordict.get("action")))
        return self._step_output(
            tensordict,
            terminated=self.is_terminal(state),
            observation=self.observation_from_state(state),
            state=state,
            reward=reward,
        )
