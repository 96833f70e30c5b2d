"""A planar two-link arm driven by antagonistic McKibben pneumatic muscles: deck 001's planned project,
"learn to control a robot arm: for each joint two muscles are used, McKibben actuators which work on
air pressure ... highly non-linear" (issue 23 section 2).

Batched and stateless in TorchRL's sense, like :mod:`rltorch.envs.space`: the physical state
``"state"`` = [q1, q2, w1, w2, p1, p2, p3, p4, target_x, target_y, held] and ``"step_count"`` travel
in the tensordict, so ``_step`` is a pure function of its input and ``env.dynamics(state, action)``
is the exact model of every copy (the target and the hold counter sit in the state). Keys:
``"observation"`` [*B, 13], ``"state"`` [*B, 11], ``"step_count"`` [*B, 1] int64, ``"action"``
[*B, 4] (pressure commands, bar), ``"reward"`` [*B, 1], ``"is_success"`` and the done flags [*B, 1]
bool. Resets honour ``"_reset"`` and ``set_state`` as the other plants' do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn

from rltorch.envs.batched import BatchedTorchEnv, _as_batch_size, _as_dtype, _as_max_steps
from rltorch.envs.spec import VIDEO_SIZE, EnvCapabilities, StateSpace
from rltorch.errors import ConfigError, check_finite_action, check_integer, check_number

__all__ = ["MuscleArmEnv", "MuscleArmObservationToState", "mckibben_force"]

STATE_NAMES = ("q1", "q2", "w1", "w2", "p1", "p2", "p3", "p4", "target_x", "target_y", "held")
MUSCLES = ("shoulder flexor", "shoulder extensor", "elbow flexor", "elbow extensor")
BAR = 1e5  # Pa


def mckibben_force(pressure, length, thread_length: float, turns: float):
    """Chou & Hannaford (1996) static model of a McKibben muscle, F = (P b^2 / (4 pi n^2)) (3 L^2 / b^2 - 1),
    clipped at 0 (a muscle only pulls): P gauge pressure (Pa), L its length (m), b the thread length (m),
    n the number of turns of a thread. Tensors broadcast; F in N."""
    b, n = thread_length, turns
    return (pressure * b**2 / (4 * math.pi * n**2) * (3 * length**2 / b**2 - 1)).clamp(min=0.0)


def _pair(value, key: str, *, low: float | None = None, strict: bool = False) -> tuple[float, float]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise ConfigError(f"{key} must be two numbers [shoulder, elbow], got {value!r}")
    return (
        check_number(value[0], f"{key}[0]", low=low, strict=strict),
        check_number(value[1], f"{key}[1]", low=low, strict=strict),
    )


class MuscleArmObservationToState(nn.Module):
    """[q, w, p, target - ee, target, held / hold_steps] -> [q, w, p, target, held]."""

    def __init__(self, hold_steps: int):
        super().__init__()
        self.hold_steps = hold_steps

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.cat([obs[..., :8], obs[..., 10:12], obs[..., 12:13] * self.hold_steps], -1)


class MuscleArmEnv(BatchedTorchEnv):
    """A two-link arm in a vertical plane, each joint pulled by a flexor and an extensor McKibben muscle.

    **Kinematics.** Joint angles q1 (shoulder, from the downward vertical) and q2 (elbow, relative to
    the upper arm), links l1, l2: elbow l1 (sin q1, -cos q1), end effector
    e = elbow + l2 (sin(q1 + q2), -cos(q1 + q2)); q = 0 hangs straight down.

    **Pressures.** The action u = 4 pressure commands in [0, max_pressure] bar (shoulder flexor,
    shoulder extensor, elbow flexor, elbow extensor), held over a step of ``dt``; a ConfigError
    outside those bounds or not finite (``dynamics`` itself clips). Each muscle's gauge pressure
    follows the first-order lag p' = (u - p) / tau (``pressure_time_constant`` tau = 0.1 s, the order of
    a proportional valve feeding a muscle through a short tube), integrated exactly inside the step:
    p(t) = u + (p_0 - u) exp(-t / tau).

    **Muscles.** Chou & Hannaford (1996), "Measurement and modeling of McKibben pneumatic artificial
    muscles", IEEE Trans. Robotics and Automation 12(1): F_s = (P b^2 / (4 pi n^2)) (3 L^2 / b^2 - 1)
    (:func:`mckibben_force`), with b = ``thread_length`` = 0.32 m and n = ``turns`` = 2.5: a muscle of
    maximal diameter D0 = b / (n pi) = 4.1 cm (braid at 90 degrees), 0.25 m long at q = 0
    (``muscle_length``), pulling 1067 N at L = 0.3 m and 5 bar, zero at L = b / sqrt(3) = 0.185 m (the
    values are ours, at the scale of 30-40 mm commercial muscles, not the paper's specimens). Lengths
    on pulleys of radius r_j (``moment_arms`` [0.03, 0.025] m): L_flex = L0 - r_j q_j, L_ext = L0 + r_j q_j,
    so the flexor shortens as q_j grows. The force-velocity term (ours, linear): F = F_s clip(1 + L' /
    v_d, 0, 2) with v_d = ``damping_speed`` = 1 m/s: a lengthening muscle pulls harder, a shortening one
    less, a damping that grows with the pressures. Joint torque tau_j = r_j (F_flex - F_ext); with equal
    pressures P on a pair this is the spring -12 P L0 r_j^2 q_j / (4 pi n^2) (17.2 N m / rad at 5 bar on
    the shoulder): the co-contraction is the stiffness.

    **Links.** Uniform rods (``link_lengths`` [0.3, 0.3] m, ``link_masses`` [1.0, 0.8] kg, centres
    at half length lc_i, inertias I_i = m_i l_i^2 / 12) under gravity g = 9.81 m/s^2 with viscous joint
    friction (``friction`` [0.5, 0.3] N m s / rad):

        M(q) q'' + C(q, q') q' + g(q) = tau - friction * q',
        M11 = I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2), M12 = I2 + m2 (lc2^2 + l1 lc2 cos q2),
        M22 = I2 + m2 lc2^2, C q' = h (-q2' (2 q1' + q2'), q1'^2) with h = m2 l1 lc2 sin q2,
        g(q) = ((m1 lc1 + m2 l1) g sin q1 + m2 lc2 g sin(q1 + q2), m2 lc2 g sin(q1 + q2)),

    (q, q') integrated by ``substeps`` = 4 classical RK4 steps of dt / substeps (dt = 0.05 s: 12.5 ms),
    the pressures exact. Joint stops at |q_j| <= ``joint_limits`` [1.6, 2.0] rad are inelastic (after
    each substep q_j is clipped and an outward q_j' set to 0); the limits keep every muscle within
    (b / sqrt(3), b], where the model holds (checked at construction). With no muscle and no friction
    the energy E = q'^T M q' / 2 + V(q) is conserved up to RK4's error (tests/test_muscle_arm.py).

    **Non-linear sources modelled**: the force-length law (F grows with L^2, tenfold over the range),
    the pressure lag, the force-velocity factor, the force clipped at 0 and the arm's own dynamics
    (M(q), Coriolis, gravity). **Not modelled**: hysteresis (the braid's friction: the static curve is
    the same loaded and unloaded), the tube's dead time, the bladder's elasticity and the
    pressure-volume coupling of the air.

    **Task.** Reach a target and hold it: targets are the end effector at q* ~ U(``target_low``,
    ``target_high``) = U([-1, 0.3], [1, 1.8]) rad (an elbow bent one way: the inverse kinematics has one
    answer there, :meth:`inverse_kinematics`), a fresh one per episode; starts at rest, q ~
    U[-start_spread, start_spread]^2 (0.1 rad), the muscles empty. ``held`` counts the steps in a row
    with |e - target| <= ``tolerance`` (2 cm), capped at hold_steps = round(``hold_time`` / dt) (1 s:
    20 steps); ``is_success`` = held >= hold_steps. Reward of (x, u, x') = -``distance_cost`` |e' -
    target| (10 per m) - ``pressure_cost`` sum(u) (0.02 per bar) + ``hold_reward`` [|e' - target| <=
    tolerance] (0 by default; the TD3 preset's 1 makes the 2 cm ring worth more than the pressure
    that holds the arm there): both pressures of a pair are free, so stiffness is a choice of the
    learner, at a price. Episodes never terminate; truncated at
    ``max_steps`` = 100 (5 s). Observation [q, w, p (bar), target - e, target, held / hold_steps] in a
    box (joint speeds bounded by ``max_speed`` for scaling only).
    """

    _supports_set_state = True
    state_dim = 11
    obs_dim = 13

    def __init__(
        self,
        batch_size=(),
        *,
        dt: float = 0.05,
        substeps: int = 4,
        max_pressure: float = 5.0,
        pressure_time_constant: float = 0.1,
        thread_length: float = 0.32,
        turns: float = 2.5,
        muscle_length: float = 0.25,
        damping_speed: float = 1.0,
        moment_arms=(0.03, 0.025),
        joint_limits=(1.6, 2.0),
        link_lengths=(0.3, 0.3),
        link_masses=(1.0, 0.8),
        friction=(0.5, 0.3),
        gravity: float = 9.81,
        target_low=(-1.0, 0.3),
        target_high=(1.0, 1.8),
        start_spread: float = 0.1,
        tolerance: float = 0.02,
        hold_time: float = 1.0,
        distance_cost: float = 10.0,
        pressure_cost: float = 0.02,
        hold_reward: float = 0.0,
        max_speed: float = 10.0,
        max_steps: int = 100,
        render_size: int | None = None,
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        self.dt = check_number(dt, "dt", low=0.0, strict=True)
        self.substeps = check_integer(substeps, "substeps", low=1)
        if self.dt / substeps > 0.025:
            raise ConfigError(
                f"dt / substeps must be <= 0.025 s (RK4 on the stiffest co-contraction diverges above: NaN "
                f"at 0.05 s under random pressures), got dt={dt!r}, substeps={substeps!r}"
            )
        self.max_pressure = check_number(max_pressure, "max_pressure", low=0.0, strict=True)
        self.tau = check_number(pressure_time_constant, "pressure_time_constant", low=0.0, strict=True)
        self.thread_length = check_number(thread_length, "thread_length", low=0.0, strict=True)
        self.turns = check_number(turns, "turns", low=0.0, strict=True)
        self.muscle_length = check_number(muscle_length, "muscle_length", low=0.0, strict=True)
        self.damping_speed = check_number(damping_speed, "damping_speed", low=0.0, strict=True)
        self.moment_arms = _pair(moment_arms, "moment_arms", low=0.0, strict=True)
        self.joint_limits = _pair(joint_limits, "joint_limits", low=0.0, strict=True)
        self.link_lengths = _pair(link_lengths, "link_lengths", low=0.0, strict=True)
        self.link_masses = _pair(link_masses, "link_masses", low=0.0, strict=True)
        self.friction = _pair(friction, "friction", low=0.0)
        self.gravity_accel = check_number(gravity, "gravity", low=0.0)
        shortest = self.thread_length / math.sqrt(3)
        for j, joint in enumerate(("shoulder", "elbow")):
            swing = self.moment_arms[j] * self.joint_limits[j]
            low, high = self.muscle_length - swing, self.muscle_length + swing
            if high > self.thread_length or low <= shortest:
                raise ConfigError(
                    f"muscle_length +- moment_arms[{j}] * joint_limits[{j}] (the {joint} muscles' lengths "
                    f"{low:.4g}..{high:.4g} m) must lie within (thread_length / sqrt(3), thread_length] = "
                    f"({shortest:.4g}, {self.thread_length:.4g}] m, where the McKibben model holds"
                )
        self.target_low = _pair(target_low, "target_low")
        self.target_high = _pair(target_high, "target_high")
        for j in range(2):
            if not -self.joint_limits[j] <= self.target_low[j] <= self.target_high[j] <= self.joint_limits[j]:
                raise ConfigError(
                    f"target_low[{j}] <= target_high[{j}] must lie within the joint limits "
                    f"[-{self.joint_limits[j]}, {self.joint_limits[j]}], got {self.target_low[j]}, "
                    f"{self.target_high[j]}"
                )
        if self.target_low[1] * self.target_high[1] < 0:
            raise ConfigError(
                f"target_low[1]..target_high[1] (the elbow) must not straddle 0 (one inverse-kinematics "
                f"answer per target), got {self.target_low[1]}..{self.target_high[1]}"
            )
        self.start_spread = check_number(start_spread, "start_spread", low=0.0)
        if self.start_spread > min(self.joint_limits):
            raise ConfigError(
                f"start_spread must be <= the joint limits {self.joint_limits}, got {start_spread!r}"
            )
        self.tolerance = check_number(tolerance, "tolerance", low=0.0, strict=True)
        self.hold_time = check_number(hold_time, "hold_time", low=0.0, strict=True)
        self.hold_steps = max(1, round(self.hold_time / self.dt))
        self.distance_cost = check_number(distance_cost, "distance_cost", low=0.0)
        self.pressure_cost = check_number(pressure_cost, "pressure_cost", low=0.0)
        self.hold_reward = check_number(hold_reward, "hold_reward", low=0.0)
        self.max_speed = check_number(max_speed, "max_speed", low=0.0, strict=True)
        self.render_size = (
            None
            if render_size is None
            else check_integer(render_size, "render_size", low=8, what=" (pixels) or null")
        )
        self._constants: dict = {}
        super().__init__(device=device, batch_size=_as_batch_size(batch_size))
        self.max_steps = _as_max_steps(max_steps)
        self.dtype = _as_dtype(dtype)
        self._make_specs()
        self.rng = torch.Generator(device=self.device)
        self.set_seed(seed)
        self._last_state: torch.Tensor | None = None

    # -- what the env declares -------------------------------------------------------------------

    def state_space(self) -> StateSpace:
        """The box of (q, w, p, target, held), the observation map both ways and the frames."""
        low, high = self._state_box()
        return StateSpace(
            low.float(),
            high.float(),
            (),
            STATE_NAMES,
            MuscleArmObservationToState(self.hold_steps),
            self.observation_from_state,
            self.render,
        )

    def capabilities(self) -> EnvCapabilities:
        """The state box, the exact model ``dynamics`` (never terminating), snapshots, frames, dt."""
        return EnvCapabilities(
            state=self.state_space(),
            dynamics=self.dynamics,
            can_snapshot=True,
            can_render=True,
            dt=self.dt,
            episode_steps=self.max_steps,
        )

    @property
    def action_low(self) -> torch.Tensor:
        return torch.zeros(4, dtype=self.dtype, device=self.device)

    @property
    def action_high(self) -> torch.Tensor:
        return torch.full((4,), self.max_pressure, dtype=self.dtype, device=self.device)

    @property
    def reach(self) -> float:
        return self.link_lengths[0] + self.link_lengths[1]

    def _state_box(self) -> tuple[torch.Tensor, torch.Tensor]:
        (a, b), s, p, r = self.joint_limits, self.max_speed, self.max_pressure, self.reach
        low = torch.tensor([-a, -b, -s, -s, 0, 0, 0, 0, -r, -r, 0], dtype=self.dtype)
        high = torch.tensor([a, b, s, s, p, p, p, p, r, r, self.hold_steps], dtype=self.dtype)
        return low, high

    def _make_specs(self) -> None:
        (a, b), s, p, r = self.joint_limits, self.max_speed, self.max_pressure, self.reach
        obs_low = torch.tensor([-a, -b, -s, -s, 0, 0, 0, 0, -2 * r, -2 * r, -r, -r, 0], dtype=self.dtype)
        obs_high = torch.tensor([a, b, s, s, p, p, p, p, 2 * r, 2 * r, r, r, 1], dtype=self.dtype)
        state_low, state_high = self._state_box()
        self._set_box_specs((obs_low, obs_high), (state_low, state_high), (self.action_low, self.action_high))

    # -- the model ---------------------------------------------------------------------------------

    def forward_kinematics(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[..., 2] joint angles -> (elbow [..., 2], end effector [..., 2]) in m, y up."""
        l1, l2 = self.link_lengths
        q1, q12 = q[..., 0:1], q[..., 0:1] + q[..., 1:2]
        elbow = torch.cat([l1 * q1.sin(), -l1 * q1.cos()], -1)
        return elbow, elbow + torch.cat([l2 * q12.sin(), -l2 * q12.cos()], -1)

    def inverse_kinematics(self, target: torch.Tensor) -> torch.Tensor:
        """[..., 2] end-effector positions -> [..., 2] joint angles with q2 >= 0 (the elbow bent as the
        targets are drawn): cos q2 = (d^2 - l1^2 - l2^2) / (2 l1 l2), q1 = atan2(x, -y) - atan2(l2 sin q2,
        l1 + l2 cos q2); a target out of reach gets the stretched arm pointing at it."""
        l1, l2 = self.link_lengths
        x, y = target[..., 0], target[..., 1]
        cos_q2 = ((x.square() + y.square() - l1**2 - l2**2) / (2 * l1 * l2)).clamp(-1.0, 1.0)
        q2 = torch.acos(cos_q2)
        q1 = torch.atan2(x, -y) - torch.atan2(l2 * q2.sin(), l1 + l2 * cos_q2)
        return torch.stack([q1, q2], -1)

    def _constant(self, name: str, like: torch.Tensor) -> torch.Tensor:
        """A constant of the model as a tensor of ``like``'s dtype and device (cached): ``arm`` [2, 4]
        maps q to the muscles' length changes, ``r`` [4, 2] the muscles' forces to joint torques,
        ``gravity`` [3, 2] (sin q1, sin q2, sin(q1 + q2)) to g(q), ``coriolis`` [4, 2] the products
        w_i w_j to C(q, q') q' / h, ``friction`` [2]."""
        key = (name, like.dtype, like.device)
        if key not in self._constants:
            (r1, r2), (l1, l2), (m1, m2), g = (
                self.moment_arms,
                self.link_lengths,
                self.link_masses,
                self.gravity_accel,
            )
            shoulder, elbow = (m1 * l1 / 2 + m2 * l1) * g, m2 * l2 / 2 * g
            values = {
                "arm": [[-r1, r1, 0.0, 0.0], [0.0, 0.0, -r2, r2]],
                "r": [[r1, 0.0], [-r1, 0.0], [0.0, r2], [0.0, -r2]],
                "gravity": [[shoulder, 0.0], [0.0, 0.0], [elbow, elbow]],
                "coriolis": [[0.0, 1.0], [-1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]],
                "friction": list(self.friction),
            }[name]
            self._constants[key] = torch.tensor(values, dtype=like.dtype, device=like.device)
        return self._constants[key]

    def muscle_lengths(self, q: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[..., 2] angles and speeds -> (L [..., 4], L' [..., 4]) of (flexor, extensor) per joint."""
        arm = self._constant("arm", q)
        return self.muscle_length + q @ arm, w @ arm

    def muscle_forces(self, q: torch.Tensor, w: torch.Tensor, pressure: torch.Tensor) -> torch.Tensor:
        """[..., 4] muscle forces (N) at angles q, speeds w and pressures (bar): Chou & Hannaford's F_s
        times the force-velocity factor clip(1 + L' / v_d, 0, 2)."""
        length, speed = self.muscle_lengths(q, w)
        static = mckibben_force(pressure * BAR, length, self.thread_length, self.turns)
        return static * (1 + speed / self.damping_speed).clamp(0.0, 2.0)

    def joint_torques(self, q: torch.Tensor, w: torch.Tensor, pressure: torch.Tensor) -> torch.Tensor:
        """[..., 2]: tau_j = r_j (F_flex - F_ext)."""
        force = self.muscle_forces(q, w, pressure)
        return force @ self._constant("r", q)

    def _inertia(self, q2: torch.Tensor):
        (l1, l2), (m1, m2) = self.link_lengths, self.link_masses
        lc1, lc2 = l1 / 2, l2 / 2
        i1, i2 = m1 * l1**2 / 12, m2 * l2**2 / 12
        c2 = q2.cos()
        m11 = (i1 + i2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2)) + (2 * m2 * l1 * lc2) * c2
        m12 = (i2 + m2 * lc2**2) + (m2 * l1 * lc2) * c2
        return m11, m12, i2 + m2 * lc2**2

    def gravity_torques(self, q: torch.Tensor) -> torch.Tensor:
        """[..., 2]: g(q) = dV/dq."""
        return self._sines(q) @ self._constant("gravity", q)

    @staticmethod
    def _sines(q: torch.Tensor) -> torch.Tensor:
        """[..., 2] -> [..., 3]: sin q1, sin q2, sin(q1 + q2)."""
        return torch.cat([q, q[..., 0:1] + q[..., 1:2]], -1).sin()

    def energy(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 11] -> [...]: the links' mechanical energy q'^T M(q) q' / 2 + V(q), V = 0 hanging down."""
        (l1, l2), (m1, m2), g = self.link_lengths, self.link_masses, self.gravity_accel
        q1, q2, w1, w2 = state[..., 0], state[..., 1], state[..., 2], state[..., 3]
        m11, m12, m22 = self._inertia(q2)
        kinetic = 0.5 * (m11 * w1**2 + 2 * m12 * w1 * w2 + m22 * w2**2)
        height = m1 * l1 / 2 * (1 - q1.cos()) + m2 * (l1 * (1 - q1.cos()) + l2 / 2 * (1 - (q1 + q2).cos()))
        return kinetic + g * height

    def acceleration(self, q: torch.Tensor, w: torch.Tensor, pressure: torch.Tensor) -> torch.Tensor:
        """[..., 2]: q'' = M(q)^-1 (tau - C(q, q') q' - g(q) - friction q') (the 2 x 2 inverse written out)."""
        (l1, l2), m2 = self.link_lengths, self.link_masses[1]
        m11, m12, m22 = self._inertia(q[..., 1:2])
        sines = self._sines(q)
        products = (w.unsqueeze(-1) * w.unsqueeze(-2)).flatten(-2)
        coriolis = ((m2 * l1 * l2 / 2) * sines[..., 1:2]) * (products @ self._constant("coriolis", q))
        rhs = (
            self.joint_torques(q, w, pressure)
            - coriolis
            - sines @ self._constant("gravity", q)
            - self._constant("friction", q) * w
        )
        r1, r2 = rhs[..., 0:1], rhs[..., 1:2]
        a = torch.cat([m22 * r1 - m12 * r2, m11 * r2 - m12 * r1], -1)
        return a / (m11 * m22 - m12.square())

    def end_effector_distance(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 11] -> [...]: |e - target| (m)."""
        return (self.forward_kinematics(state[..., 0:2])[1] - state[..., 8:10]).norm(dim=-1)

    def success(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 11] -> [...] bool: within the tolerance for hold_steps steps in a row."""
        return state[..., 10] >= self.hold_steps - 0.5

    def dynamics(self, state: torch.Tensor, action: torch.Tensor):
        """One dt step for any batch: ([..., 11], [..., 4]) -> (state' [..., 11], reward [..., 1]).

        RK4 on (q, q') with the pressures exact inside the step, joint stops after each substep (the
        class docstring has the equations and the reward)."""
        u = action.to(state.dtype).clamp(0.0, self.max_pressure)
        q, w, p0, target, held = (
            state[..., 0:2],
            state[..., 2:4],
            state[..., 4:8],
            state[..., 8:10],
            state[..., 10:11],
        )
        h = self.dt / self.substeps
        limit = torch.tensor(self.joint_limits, dtype=state.dtype, device=state.device)

        def pressure(t):
            return u + (p0 - u) * math.exp(-t / self.tau)

        t = 0.0
        for _ in range(self.substeps):
            k1q, k1w = w, self.acceleration(q, w, pressure(t))
            mid = pressure(t + 0.5 * h)
            k2q, k2w = w + 0.5 * h * k1w, self.acceleration(q + 0.5 * h * k1q, w + 0.5 * h * k1w, mid)
            k3q, k3w = w + 0.5 * h * k2w, self.acceleration(q + 0.5 * h * k2q, w + 0.5 * h * k2w, mid)
            k4q, k4w = w + h * k3w, self.acceleration(q + h * k3q, w + h * k3w, pressure(t + h))
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            w = w + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
            stopped = ((q >= limit) & (w > 0)) | ((q <= -limit) & (w < 0))
            q = torch.maximum(torch.minimum(q, limit), -limit)
            w = torch.where(stopped, torch.zeros_like(w), w)
            t += h
        distance = (self.forward_kinematics(q)[1] - target).norm(dim=-1, keepdim=True)
        held = torch.where(
            distance <= self.tolerance, (held + 1).clamp(max=self.hold_steps), torch.zeros_like(held)
        )
        next_state = torch.cat([q, w, pressure(self.dt), target, held], -1)
        reward = -self.distance_cost * distance - self.pressure_cost * u.sum(-1, keepdim=True)
        if self.hold_reward:
            reward = reward + self.hold_reward * (distance <= self.tolerance).to(reward.dtype)
        return next_state, reward

    def observation_from_state(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 11] (q, w, p, target, held) -> [..., 13] (q, w, p, target - e, target, held / hold_steps)."""
        effector = self.forward_kinematics(state[..., 0:2])[1]
        return torch.cat(
            [
                state[..., :8],
                state[..., 8:10] - effector,
                state[..., 8:10],
                state[..., 10:11] / self.hold_steps,
            ],
            -1,
        )

    # -- the env -----------------------------------------------------------------------------------

    def _uniform(self, low, high) -> torch.Tensor:
        low = torch.as_tensor(low, dtype=self.dtype, device=self.device)
        high = torch.as_tensor(high, dtype=self.dtype, device=self.device)
        sample = torch.rand(
            (*self.batch_size, low.numel()), generator=self.rng, device=self.device, dtype=self.dtype
        )
        return low + (high - low) * sample

    def _initial_state(self) -> torch.Tensor:
        """q ~ U[-s, s]^2 at rest, empty muscles, target = e(q*) with q* ~ U(target box), in that order."""
        s = self.start_spread
        q = self._uniform((-s, -s), (s, s))
        target = self.forward_kinematics(self._uniform(self.target_low, self.target_high))[1]
        zeros = torch.zeros((*self.batch_size, 6), dtype=self.dtype, device=self.device)
        held = (self.forward_kinematics(q)[1] - target).norm(dim=-1, keepdim=True) <= self.tolerance
        return torch.cat([q, zeros, target, held.to(self.dtype)], -1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        state = self._reset_state(tensordict, kwargs.get("set_state"))
        self._last_state = state
        return self._reset_output(
            tensordict,
            observation=self.observation_from_state(state),
            state=state,
            is_success=self.success(state).unsqueeze(-1),
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = check_finite_action(tensordict.get("action"))
        slack = 1e-6 * self.max_pressure
        outside = (action < -slack) | (action > self.max_pressure + slack)
        if bool(outside.any()):
            raise ConfigError(
                f"action must lie in [0, {self.max_pressure}]^4 (pressure commands, bar: {', '.join(MUSCLES)}), "
                f"got {action[outside.any(-1)][:3].tolist()} among the copies"
            )
        state, reward = self.dynamics(tensordict.get("state"), action)
        self._last_state = state
        return self._step_output(
            tensordict,
            observation=self.observation_from_state(state),
            state=state,
            reward=reward,
            is_success=self.success(state).unsqueeze(-1),
        )

    # -- frames ------------------------------------------------------------------------------------

    def render(self, states: torch.Tensor, size: int = VIDEO_SIZE) -> np.ndarray:
        """States [T, 11] -> frames [T, 3, H, W] uint8, ``size`` pixels a side: the links (white), the
        target with its tolerance (green ring; filled once held), the end effector (red) and the four
        pressures as bars along the bottom (blue, full height = max_pressure)."""
        states = states.detach().reshape(-1, 11).cpu().double()
        elbows, effectors = (part.numpy() for part in self.forward_kinematics(states[:, 0:2]))
        states = states.numpy()
        half = 1.1 * self.reach
        pixel = 2 * half / size
        coords = (np.arange(size) + 0.5) * pixel - half
        xx, yy = np.meshgrid(coords, -coords)
        base = np.full((size, size, 3), (20, 22, 28), dtype=np.uint8)
        base[np.hypot(xx, yy) <= 2 * pixel] = (150, 150, 150)
        frames = np.empty((len(states), size, size, 3), dtype=np.uint8)
        bar_width, bar_height = size // 12, size // 6
        for t, state in enumerate(states):
            frame = base.copy()
            target = state[8:10]
            ring = np.hypot(xx - target[0], yy - target[1])
            green = (
                ring <= max(self.tolerance, 1.5 * pixel)
                if state[10] >= self.hold_steps - 0.5
                else (np.abs(ring - max(self.tolerance, 1.5 * pixel)) <= pixel)
            )
            frame[green] = (60, 200, 90)
            for start, end in (((0.0, 0.0), elbows[t]), (elbows[t], effectors[t])):
                dx, dy = end[0] - start[0], end[1] - start[1]
                along = ((xx - start[0]) * dx + (yy - start[1]) * dy) / max(dx * dx + dy * dy, 1e-12)
                along = np.clip(along, 0.0, 1.0)
                gap = np.hypot(xx - start[0] - along * dx, yy - start[1] - along * dy)
                frame[gap <= 1.5 * pixel] = (235, 235, 235)
            frame[np.hypot(xx - effectors[t][0], yy - effectors[t][1]) <= 3 * pixel] = (220, 60, 60)
            for i, pressure in enumerate(state[4:8]):
                height = int(round(bar_height * min(max(pressure / self.max_pressure, 0.0), 1.0)))
                left = 2 + i * (bar_width + 2)
                if height:
                    frame[size - 2 - height : size - 2, left : left + bar_width] = (70, 110, 230)
            frames[t] = frame
        return frames.transpose(0, 3, 1, 2)

    def render_frames(self) -> list[np.ndarray]:
        """One [H, W, 3] uint8 frame per copy of the last reset or step (``render_size`` pixels)."""
        if self.render_size is None:
            raise ConfigError("render_frames needs an env built with render_size (pixels a side)")
        if self._last_state is None:
            raise ConfigError("render_frames needs a reset first")
        states = self._last_state.reshape(-1, 11)
        return [self.render(state, self.render_size)[0].transpose(1, 2, 0) for state in states]
