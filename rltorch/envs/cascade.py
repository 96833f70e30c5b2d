"""Cascade control of the cart-mounted inverted pendulum (deck 000 slides 54-56).

"Outer, position loop: classical PID; inner, angle loop: actor-critic." The env holds the
cart-pole (the physics of :class:`~rltorch.envs.cartpole.CartPoleEnv`, reused through its
``dynamics``) and the outer loop, a batched :class:`~rltorch.control.PID` on the cart position x.
The agent is the inner loop: it sees the angle error and the angular velocity and pushes the cart.

Per step k (tau = 0.02 s), with e_k = theta_k - theta_ref_k:

    observation_k = [e_k, theta_dot_k]                     (the axes of slide 55's surfaces)
    F_k = clip(action_k, -force_max, force_max)            (the agent's force, N)
    state_{k+1} = CartPoleEnv.dynamics(state_k, F_k)
    x_ref_{k+1} = a new draw U[reference_low, reference_high) every ``reference_period`` s, else x_ref_k
    theta_ref_{k+1} = clip(PID(x_ref_{k+1}, x_{k+1}), -theta_ref_max, theta_ref_max)
    r_{k+1} = -(q_e e_{k+1}^2 + q_w theta_dot_{k+1}^2 + q_u (F_k / force_max)^2) - penalty [terminated]

Sign of the outer loop: theta > 0 is the pole leaning toward +x, and a pole held at a constant
angle theta makes the cart accelerate at g tan(theta). To move the cart right (x_ref > x) the
pole must lean right first, so theta_ref = +Kp (x_ref - x) + Ki int(x_ref - x) - Kd x_dot: the
PID's error is x_ref - x with all gains >= 0 (its derivative acts on the measurement x, so a
reference step gives no derivative kick). With an ideal inner loop (theta = theta_ref) the outer
plant is x'' = g theta_ref, and the default PD gains Kp = 0.07 rad/m, Kd = 0.1 rad s/m place its
poles at s^2 + g Kd s + g Kp = s^2 + 0.98 s + 0.69 (omega_n = 0.83 rad/s, zeta = 0.59): a slow
outer loop, well below the inner loop's bandwidth. A faster one fails: the cart's acceleration
has a non-minimum-phase zero at sqrt(3 g / 4 l) = 3.8 rad/s (to lean the pole right the cart
first moves left), and with a classical inner loop F = 50 e + 8 theta_dot, Kp = 0.1 with Kd = 0.2
settled into a +-0.1 rad limit cycle until the cart left the track, and Kd = 0.12 with
Kp >= 0.05 lost most episodes with a softer inner loop (25 e + 4 theta_dot). Ki defaults to 0: with the learned inner loop, Ki = 0.01
removed the small position offset (0.03 m on a 0.5 m step) but overshot by 38 % instead of 2 %.
theta_ref is clipped to +-0.1 rad (5.7 deg), so the PID asks for at most a 0.1 rad lean.

Limits: terminated when the cart leaves the track (|x| > 2.4 m, CartPole's) or |theta| > 0.4 rad
(23 deg, chosen to leave a learning actor room around references of up to 5.7 deg; CartPole's
12 deg was not tried). Truncated after ``max_steps`` (1000 = 20 s). The default reward weights
q_e = 10 / rad^2, q_w = 0.5 s^2 / rad^2, q_u = 0.1 and penalty = 100 make a typical tracking
step cost about 0.01-0.1 and a fall cost far more than the rest of a well-balanced episode.

Keys: ``"observation"`` [*B, 2] = [e, theta_dot]; ``"state"`` [*B, 4] = [x, x_dot, theta,
theta_dot]; ``"x_ref"`` [*B, 1] (m); ``"theta_ref"`` [*B, 1] (rad); ``"step_count"`` [*B, 1]
int64; ``"action"`` [*B, 1] (N); ``"reward"``, ``"done"`` / ``"terminated"`` / ``"truncated"``.
``"state"``, ``"x_ref"`` and ``"step_count"`` travel in the tensordict (the state spec); the
PID's integral and previous measurement live in the env (``env.pid``'s buffers, one row per copy),
so unlike the pendulums this env is stateful: a (partial) reset restarts the PID of the reset
copies only. ``env.reset(td, set_state=True)`` starts the (masked) copies from ``td["state"]``
and ``td["x_ref"]`` (the demo's step response); a partial reset of a tensordict that still holds
the current states must pass ``set_state=False`` (rollouts and collectors do).
``reference_period=None`` keeps the reference constant for the whole episode.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded

from rltorch.control import PID
from rltorch.envs.batched import BatchedTorchEnv, _as_batch_size, _as_dtype, _as_max_steps
from rltorch.envs.cartpole import CartPoleEnv
from rltorch.envs.pendulum import StateBounds
from rltorch.envs.spec import EnvCapabilities, StateSpace
from rltorch.errors import ConfigError, check_finite_action, check_positive

__all__ = ["CascadeCartPoleEnv"]


def _nonnegative(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if not (math.isfinite(number) and number >= 0.0):
        raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def _finite_positive(value, name: str) -> float:
    try:
        number = check_positive(value, name)
    except (TypeError, ValueError) as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}") from None
    if not math.isfinite(number):
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return number


class CascadeCartPoleEnv(BatchedTorchEnv):
    """The cart-pole with an outer PID position loop; the agent closes the inner angle loop.

    Args:
        batch_size: copies stepped together.
        max_steps: truncation (default 1000 steps = 20 s).
        force_max: the force bound in N (default 10, CartPole's force_mag).
        theta_threshold: the angle limit in rad (default 0.4).
        kp, ki, kd: the outer PID's gains (>= 0), from x_ref - x in m to theta_ref in rad.
        theta_ref_max: the clip of theta_ref in rad (> 0, below theta_threshold).
        reference_range: (low, high) of the uniformly drawn position reference, inside the track.
        reference_period: seconds between reference steps (a positive multiple of tau), or None.
        reward_weights: (q_e, q_w, q_u) of the quadratic cost, each >= 0.
        termination_penalty: subtracted from the reward of a terminating step (>= 0).
        reset_low, reset_high: the start box of the cart-pole's state (CartPoleEnv's; +-0.05).
    """

    _supports_set_state = True

    obs_dim = 2
    observation_names = ("angle error", "angular velocity")
    # the box of the observation (e, theta_dot) the grid approximators and surfaces cover
    state_bounds = StateBounds(torch.tensor([-0.5, -3.0]), torch.tensor([0.5, 3.0]))

    def __init__(
        self,
        batch_size=(),
        *,
        max_steps: int = 1000,
        force_max: float = 10.0,
        theta_threshold: float = 0.4,
        kp: float = 0.07,
        ki: float = 0.0,
        kd: float = 0.1,
        theta_ref_max: float = 0.1,
        reference_range=(-1.0, 1.0),
        reference_period: float | None = 5.0,
        reward_weights=(10.0, 0.5, 0.1),
        termination_penalty: float = 100.0,
        reset_low=-0.05,
        reset_high=0.05,
        integrator: str = "euler",
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        shape = _as_batch_size(batch_size)
        dtype = _as_dtype(dtype)
        self.max_steps = _as_max_steps(max_steps)
        plant = CartPoleEnv(
            shape,
            max_steps=self.max_steps,
            force_max=force_max,
            theta_threshold=theta_threshold,
            reset_low=reset_low,
            reset_high=reset_high,
            integrator=integrator,
            dtype=dtype,
            device=device,
            seed=0,
        )
        self.tau = plant.tau
        self.force_max = plant.force_max
        self.theta_threshold = plant.theta_threshold
        self.x_threshold = plant.x_threshold
        gains = {name: _nonnegative(value, name) for name, value in (("kp", kp), ("ki", ki), ("kd", kd))}
        self.theta_ref_max = _finite_positive(theta_ref_max, "theta_ref_max")
        if self.theta_ref_max >= self.theta_threshold:
            raise ConfigError(
                f"theta_ref_max must be below theta_threshold ({self.theta_threshold}), got {theta_ref_max!r}"
            )
        self.reference_low, self.reference_high = self._reference_range(reference_range)
        self.reference_period, self.period_steps = self._period(reference_period)
        try:
            weights = [float(w) for w in reward_weights]
        except (TypeError, ValueError):
            raise ConfigError(f"reward_weights must be 3 numbers >= 0, got {reward_weights!r}") from None
        if len(weights) != 3 or not all(math.isfinite(w) and w >= 0 for w in weights):
            raise ConfigError(
                f"reward_weights must be 3 finite numbers >= 0 (q_e, q_w, q_u), got {reward_weights!r}"
            )
        self.reward_weights = tuple(weights)
        self.termination_penalty = _nonnegative(termination_penalty, "termination_penalty")
        super().__init__(device=device, batch_size=shape)
        self.dtype = dtype
        self.plant = plant
        self.pid = PID(
            **gains,
            dt=self.tau,
            low=-self.theta_ref_max,
            high=self.theta_ref_max,
            batch_size=shape if len(shape) else (1,),
            dtype=dtype,
            device=device,
        )
        self._make_specs()
        self.rng = plant.rng
        self.set_seed(seed)

    def capabilities(self) -> EnvCapabilities:
        """The inner loop's view (e, theta_dot) as the state box (it is the observation), the
        cart-pole's terminal test and state names, snapshots (the PID's buffers), ``max_steps``."""
        state = StateSpace(*self.state_bounds, (), self.observation_names, nn.Identity(), nn.Identity())
        return EnvCapabilities(
            state=state,
            is_terminal=self.plant.is_terminal,
            can_snapshot=True,
            episode_steps=self.max_steps,
            physical_state_names=self.plant.state_names,
        )

    # -- configuration --------------------------------------------------------------------------
    def _reference_range(self, reference_range) -> tuple[float, float]:
        try:
            low, high = (float(v) for v in reference_range)
        except (TypeError, ValueError):
            raise ConfigError(
                f"reference_range must be two numbers (low, high), got {reference_range!r}"
            ) from None
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ConfigError(f"reference_range must be finite with low <= high, got {reference_range!r}")
        if low <= -self.x_threshold or high >= self.x_threshold:
            raise ConfigError(
                f"reference_range must lie inside the track (-{self.x_threshold}, {self.x_threshold}), "
                f"got {reference_range!r}"
            )
        return low, high

    def _period(self, reference_period) -> tuple[float | None, int | None]:
        if reference_period is None:
            return None, None
        if isinstance(reference_period, bool):
            raise ConfigError(
                f"reference_period must be a number of seconds > 0 or None, got {reference_period!r}"
            )
        period = _finite_positive(reference_period, "reference_period")
        steps = period / self.tau
        if round(steps) < 1 or abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ConfigError(
                f"reference_period must be a positive multiple of the step tau = {self.tau} s, got {reference_period!r}"
            )
        return period, int(round(steps))

    def _make_specs(self) -> None:
        shape = self.batch_size

        def unbounded(size, dtype=self.dtype):
            return Unbounded(shape=(*shape, size), dtype=dtype, device=self.device)

        def state_entries():
            return {
                "state": unbounded(4),
                "x_ref": Bounded(
                    self.reference_low,
                    self.reference_high,
                    shape=(*shape, 1),
                    dtype=self.dtype,
                    device=self.device,
                ),
                "step_count": unbounded(1, torch.int64),
            }

        self.observation_spec = Composite(
            observation=unbounded(self.obs_dim),
            theta_ref=Bounded(
                -self.theta_ref_max,
                self.theta_ref_max,
                shape=(*shape, 1),
                dtype=self.dtype,
                device=self.device,
            ),
            **state_entries(),
            shape=shape,
        )
        self.state_spec = Composite(**state_entries(), shape=shape)
        self._set_control_specs(self.force_max)

    # -- pieces ---------------------------------------------------------------------------------
    def _draw_reference(self) -> torch.Tensor:
        sample = torch.rand((*self.batch_size, 1), generator=self.rng, device=self.device, dtype=self.dtype)
        return self.reference_low + (self.reference_high - self.reference_low) * sample

    def _pid_rows(self, tensor: torch.Tensor) -> torch.Tensor:
        """[*B, 1] -> the PID's [*B or 1, 1]."""
        return tensor.reshape(self.pid.integral.shape)

    def outer_loop(
        self, x_ref: torch.Tensor, x: torch.Tensor, update: torch.Tensor | None = None
    ) -> torch.Tensor:
        """One PID step: theta_ref [*B, 1] from x_ref [*B, 1] and the cart position x [*B, 1].

        ``update`` ([*B] bool): only these copies' PID state advances (the others' output is
        what they would get, their integral and previous measurement stay).
        """
        pid = self.pid
        saved = None
        if update is not None:
            saved = (pid.integral.clone(), pid.prev_measurement.clone(), pid.initialized.clone())
        theta_ref = pid(self._pid_rows(x_ref), self._pid_rows(x))
        if saved is not None:
            keep = ~update.reshape(pid.initialized.shape)
            with torch.no_grad():
                pid.integral.copy_(torch.where(keep.unsqueeze(-1), saved[0], pid.integral))
                pid.prev_measurement.copy_(torch.where(keep.unsqueeze(-1), saved[1], pid.prev_measurement))
                pid.initialized.copy_(torch.where(keep, saved[2], pid.initialized))
        return theta_ref.reshape(*self.batch_size, 1)

    @staticmethod
    def observation_from(state: torch.Tensor, theta_ref: torch.Tensor) -> torch.Tensor:
        """([..., 4], [..., 1]) -> [..., 2]: the inner loop's view [theta - theta_ref, theta_dot]."""
        return torch.stack([state[..., 2] - theta_ref[..., 0], state[..., 3]], dim=-1)

    def cost(self, observation: torch.Tensor, force: torch.Tensor) -> torch.Tensor:
        """q_e e^2 + q_w theta_dot^2 + q_u (F / force_max)^2, [..., 1]."""
        q_e, q_w, q_u = self.reward_weights
        e, w = observation[..., 0], observation[..., 1]
        u = force[..., 0].clamp(-self.force_max, self.force_max) / self.force_max
        return (q_e * e.square() + q_w * w.square() + q_u * u.square()).unsqueeze(-1)

    # -- TorchRL --------------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        shape = self.batch_size
        mask = old_state = old_ref = old_theta_ref = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            old_state = tensordict.get("state", None)
            old_ref = tensordict.get("x_ref", None)
            old_theta_ref = tensordict.get("theta_ref", None)
        reset = (
            torch.ones(shape, dtype=torch.bool, device=self.device)
            if mask is None
            else mask.reshape(shape).to(self.device)
        )
        set_state = old_state is not None and kwargs.get("set_state") is not False
        if set_state:
            if old_state.shape != (*shape, 4):
                raise ConfigError(f"state must have shape {(*shape, 4)}, got {tuple(old_state.shape)}")
            state = old_state.to(device=self.device, dtype=self.dtype)
            x_ref = (
                self._draw_reference()
                if old_ref is None
                else old_ref.to(device=self.device, dtype=self.dtype)
            )
        else:
            state = self.plant._initial_state()
            x_ref = self._draw_reference()
            if old_state is not None:
                state = torch.where(reset.unsqueeze(-1), state, old_state.to(self.dtype))
            if old_ref is not None:
                x_ref = torch.where(reset.unsqueeze(-1), x_ref, old_ref.to(self.dtype))
        self.pid.reset(reset.reshape(self.pid.initialized.shape))
        theta_ref = self.outer_loop(x_ref, state[..., :1], update=None if mask is None else reset)
        if old_theta_ref is not None and mask is not None:
            theta_ref = torch.where(reset.unsqueeze(-1), theta_ref, old_theta_ref.to(self.dtype))
        return self._reset_output(
            tensordict,
            observation=self.observation_from(state, theta_ref),
            state=state,
            x_ref=x_ref,
            theta_ref=theta_ref,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        force = check_finite_action(tensordict.get("action"))
        state, _ = self.plant.dynamics(tensordict.get("state"), force)
        count = tensordict.get("step_count") + 1
        x_ref = tensordict.get("x_ref")
        if self.period_steps is not None:
            x_ref = torch.where(count % self.period_steps == 0, self._draw_reference(), x_ref)
        theta_ref = self.outer_loop(x_ref, state[..., :1])
        observation = self.observation_from(state, theta_ref)
        terminated = self.plant.is_terminal(state)
        reward = -self.cost(observation, force) - self.termination_penalty * terminated.to(self.dtype)
        return self._step_output(
            tensordict,
            terminated=terminated,
            observation=observation,
            state=state,
            x_ref=x_ref,
            theta_ref=theta_ref,
            reward=reward,
        )
