"""A 2-D spacecraft among planets: deck 001's planned project, "path-planning problems in outer space
involving gravity forces from planets ... continuous inputs (position, velocity, direction). Crashes
into planets should be circumvented" (the last part of deck 001, issue 23 section 1).

Batched and stateless in TorchRL's sense, like the pendulums (:mod:`rltorch.envs.pendulum`): the
physical state ``"state"`` = [x, y, vx, vy, heading, goal_x, goal_y] and ``"step_count"`` travel in
the tensordict, so ``_step`` is a pure function of its input and N copies step in one tensor op; the
goal of an episode sits in the state, so ``env.dynamics(state, action)`` is the exact model of every
copy. Keys: ``"observation"`` [*B, 8], ``"state"`` [*B, 7], ``"step_count"`` [*B, 1] int64,
``"action"`` [*B, 2] (thrust, turn rate), ``"reward"`` [*B, 1], ``"is_success"`` and the done flags
[*B, 1] bool. Resets honour ``"_reset"`` and ``set_state`` as the pendulums' do.

Layouts are config: ``layout`` is a preset name of :data:`LAYOUTS` or a mapping with the same keys
(``half_width``, ``planets``: a list of {x, y, radius, mu}, ``start``: {low, high, speed},
``goal``: {low, high, radius}).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn

from rltorch.envs.batched import BatchedTorchEnv, _as_batch_size, _as_dtype, _as_max_steps
from rltorch.envs.pendulum import angle_normalize
from rltorch.envs.spec import VIDEO_SIZE, EnvCapabilities, StateSpace
from rltorch.errors import ConfigError, check_finite_action, check_integer, check_number

__all__ = ["LAYOUTS", "Layout", "Planet", "SpaceEnv", "SpaceObservationToState", "parse_layout"]

STATE_NAMES = ("x", "y", "vx", "vy", "heading", "goal_x", "goal_y")

LAYOUTS: dict[str, dict] = {
    # Start on the left, goal on the right, the big planet between them: the straight segment from
    # any start (x in [-9, -7], |y| <= 2) to any goal (x in [7, 9], |y| <= 2) crosses x = 0 at
    # |y| <= 2 < 2.5, inside the central planet, so a plan must go around it (or use its pull).
    "three_planets": {
        "half_width": 10.0,
        "planets": [
            {"x": 0.0, "y": 0.0, "radius": 2.5, "mu": 2.0},
            {"x": -3.0, "y": 6.0, "radius": 1.2, "mu": 0.5},
            {"x": 4.0, "y": -6.0, "radius": 1.5, "mu": 0.8},
        ],
        "start": {"low": [-9.0, -2.0], "high": [-7.0, 2.0], "speed": 0.0},
        "goal": {"low": [7.0, -2.0], "high": [9.0, 2.0], "radius": 1.0},
    },
}


@dataclass(frozen=True)
class Planet:
    """A point mass mu = G M at (x, y), solid out to ``radius``."""

    x: float
    y: float
    radius: float
    mu: float


@dataclass(frozen=True)
class Layout:
    """The map [-half_width, half_width]^2, its planets, and the start and goal distributions."""

    half_width: float
    planets: tuple[Planet, ...]
    start_low: tuple[float, float]
    start_high: tuple[float, float]
    start_speed: float
    goal_low: tuple[float, float]
    goal_high: tuple[float, float]
    goal_radius: float


def _point(value, key: str) -> tuple[float, float]:
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
        raise ConfigError(f"{key} must be two numbers [x, y], got {value!r}")
    return check_number(value[0], f"{key}[0]"), check_number(value[1], f"{key}[1]")


def _mapping(value, key: str, allowed: Sequence[str]) -> Mapping:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key} must be a mapping with keys {list(allowed)}, got {value!r}")
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        raise ConfigError(f"{key} has unknown keys {unknown}; allowed: {list(allowed)}")
    return value


def _box_disc_gap(low, high, planet: Planet) -> float:
    """Distance from the box [low, high] to the planet's centre, minus its radius."""
    nearest = [min(max(c, lo), hi) for c, lo, hi in zip((planet.x, planet.y), low, high, strict=True)]
    return math.hypot(nearest[0] - planet.x, nearest[1] - planet.y) - planet.radius


def parse_layout(layout) -> Layout:
    """A preset name of :data:`LAYOUTS` or a mapping -> :class:`Layout`; one ConfigError naming the bad key.

    The start and goal boxes must lie inside the map (the goal's disc too) and clear of every planet,
    or episodes would start terminated."""
    if isinstance(layout, str):
        if layout not in LAYOUTS:
            raise ConfigError(f"layout={layout!r} is not a preset; presets: {sorted(LAYOUTS)}")
        layout = LAYOUTS[layout]
    spec = _mapping(layout, "layout", ("half_width", "planets", "start", "goal"))
    for key in ("half_width", "planets", "start", "goal"):
        if key not in spec:
            raise ConfigError(f"layout.{key} is missing")
    half_width = check_number(spec["half_width"], "layout.half_width", low=0.0, strict=True)
    raw_planets = spec["planets"]
    if isinstance(raw_planets, (str, Mapping)) or not isinstance(raw_planets, Sequence) or not raw_planets:
        raise ConfigError(
            f"layout.planets must be a non-empty list of {{x, y, radius, mu}}, got {raw_planets!r}"
        )
    planets = []
    for i, raw in enumerate(raw_planets):
        key = f"layout.planets[{i}]"
        entry = _mapping(raw, key, ("x", "y", "radius", "mu"))
        missing = [name for name in ("x", "y", "radius", "mu") if name not in entry]
        if missing:
            raise ConfigError(f"{key} lacks {missing}")
        planets.append(
            Planet(
                check_number(entry["x"], f"{key}.x"),
                check_number(entry["y"], f"{key}.y"),
                check_number(entry["radius"], f"{key}.radius", low=0.0, strict=True),
                check_number(entry["mu"], f"{key}.mu", low=0.0),
            )
        )
    start = _mapping(spec["start"], "layout.start", ("low", "high", "speed"))
    goal = _mapping(spec["goal"], "layout.goal", ("low", "high", "radius"))
    boxes = {}
    for name, box in (("start", start), ("goal", goal)):
        low, high = (
            _point(box.get("low"), f"layout.{name}.low"),
            _point(box.get("high"), f"layout.{name}.high"),
        )
        if low[0] > high[0] or low[1] > high[1]:
            raise ConfigError(
                f"layout.{name}.low must be <= layout.{name}.high, got {list(low)} > {list(high)}"
            )
        margin = (
            check_number(goal.get("radius", 1.0), "layout.goal.radius", low=0.0, strict=True)
            if name == "goal"
            else 0
        )
        if min(low) - margin < -half_width or max(high) + margin > half_width:
            raise ConfigError(
                f"layout.{name} must lie inside the map [-{half_width}, {half_width}]^2"
                + (" with the goal's disc" if margin else "")
                + f", got low {list(low)}, high {list(high)}"
            )
        for i, planet in enumerate(planets):
            if _box_disc_gap(low, high, planet) <= (margin if name == "goal" else 0.0):
                raise ConfigError(f"layout.{name} box {list(low)}..{list(high)} touches layout.planets[{i}]")
        boxes[name] = (low, high)
    return Layout(
        half_width=half_width,
        planets=tuple(planets),
        start_low=boxes["start"][0],
        start_high=boxes["start"][1],
        start_speed=check_number(start.get("speed", 0.0), "layout.start.speed", low=0.0),
        goal_low=boxes["goal"][0],
        goal_high=boxes["goal"][1],
        goal_radius=check_number(goal.get("radius", 1.0), "layout.goal.radius", low=0.0, strict=True),
    )


class SpaceObservationToState(nn.Module):
    """[x, y, vx, vy, cos psi, sin psi, gx - x, gy - y] -> [x, y, vx, vy, psi, gx, gy]."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        heading = torch.atan2(obs[..., 5], obs[..., 4])
        return torch.cat([obs[..., :4], heading.unsqueeze(-1), obs[..., 6:8] + obs[..., :2]], -1)


class SpaceEnv(BatchedTorchEnv):
    """A point spacecraft in the Newtonian gravity of point-mass planets, steering to a goal disc.

    State x = (p, v, psi, g): position p, velocity v, heading psi, goal centre g. Action u =
    (a, omega): thrust a in [0, max_thrust] along the heading and turn rate omega in [-max_turn,
    max_turn], held over a step of ``dt`` (a ConfigError outside those bounds or not finite;
    ``dynamics`` itself clips). Equations of motion (Newton's law of gravitation, mu_i = G M_i):

        p' = v,   v' = -sum_i mu_i (p - c_i) / |p - c_i|^3 + a (cos psi, sin psi),   psi' = omega,

    psi integrated exactly (psi(t) = psi + omega t) and (p, v) by ``substeps`` classical RK4 steps of
    dt / substeps (4th order; with a = 0 the specific orbital energy E = |v|^2 / 2 - sum_i mu_i /
    |p - c_i| is conserved, and the drift over an orbit is measured in tests/test_space.py).

    Reward of (x, u, x') with d = |p - g|: ``progress`` (d - d') - ``fuel_cost`` a dt, plus
    ``goal_reward`` on reaching the goal and minus ``crash_penalty`` on a crash or leaving the map.
    Fuel used is a dt per step (the delta-v spent). Terminated on a crash (|p - c_i| <= R_i for a
    planet, checked at the end of each step; a step covers |v| dt, so keep that below the smallest
    diameter), on leaving the map (|x| or |y| > half_width) or at the goal (|p - g| <= goal radius,
    and |v| <= ``goal_speed`` where set: a station to stop at); ``is_success`` = goal reached
    without a crash. Truncated at ``max_steps``.

    Starts: p ~ U(start box), v ~ U[-s, s]^2 (s = layout start speed), psi ~ U[-pi, pi), g ~ U(goal
    box): a fresh start-goal pair per episode. Observation [p, v, cos psi, sin psi, g - p] in a box
    (speeds bounded by ``max_speed`` for scaling only; nothing stops a faster craft).
    """

    _supports_set_state = True
    state_dim = 7
    obs_dim = 8

    def __init__(
        self,
        batch_size=(),
        *,
        layout="three_planets",
        dt: float = 0.1,
        substeps: int = 4,
        max_thrust: float = 0.5,
        max_turn: float = math.pi,
        fuel_cost: float = 1.0,
        progress: float = 1.0,
        goal_reward: float = 10.0,
        crash_penalty: float = 10.0,
        goal_speed: float | None = None,
        max_speed: float = 3.0,
        max_steps: int = 400,
        render_size: int | None = None,
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        self.layout = parse_layout(layout)
        self.dt = check_number(dt, "dt", low=0.0, strict=True)
        self.substeps = check_integer(substeps, "substeps", low=1)
        self.max_thrust = check_number(max_thrust, "max_thrust", low=0.0, strict=True)
        self.max_turn = check_number(max_turn, "max_turn", low=0.0, strict=True)
        self.fuel_cost = check_number(fuel_cost, "fuel_cost", low=0.0)
        self.progress = check_number(progress, "progress", low=0.0)
        self.goal_reward = check_number(goal_reward, "goal_reward", low=0.0)
        self.crash_penalty = check_number(crash_penalty, "crash_penalty", low=0.0)
        self.goal_speed = (
            None if goal_speed is None else check_number(goal_speed, "goal_speed", low=0.0, strict=True)
        )
        self.max_speed = check_number(max_speed, "max_speed", low=0.0, strict=True)
        self.render_size = (
            None
            if render_size is None
            else check_integer(render_size, "render_size", low=8, what=" (pixels) or null")
        )
        super().__init__(device=device, batch_size=_as_batch_size(batch_size))
        self.max_steps = _as_max_steps(max_steps)
        self.dtype = _as_dtype(dtype)
        planets = self.layout.planets
        self._centres = torch.tensor([[p.x, p.y] for p in planets], dtype=self.dtype, device=self.device)
        self._radii = torch.tensor([p.radius for p in planets], dtype=self.dtype, device=self.device)
        self._mu = torch.tensor([p.mu for p in planets], dtype=self.dtype, device=self.device)
        self._make_specs()
        self.rng = torch.Generator(device=self.device)
        self.set_seed(seed)
        self._last_state: torch.Tensor | None = None

    # -- what the env declares -------------------------------------------------------------------

    def state_space(self) -> StateSpace:
        """The box of (p, v, psi, g) (psi periodic), the observation map both ways and the frames."""
        low, high = self._state_box()
        return StateSpace(
            low.float(),
            high.float(),
            (4,),
            STATE_NAMES,
            SpaceObservationToState(),
            self.observation_from_state,
            self.render,
        )

    def capabilities(self) -> EnvCapabilities:
        """The state box, the exact model ``dynamics`` with its terminal test, snapshots, frames, dt."""
        return EnvCapabilities(
            state=self.state_space(),
            dynamics=self.dynamics,
            is_terminal=self.is_terminal,
            can_snapshot=True,
            can_render=True,
            dt=self.dt,
            episode_steps=self.max_steps,
        )

    @property
    def action_low(self) -> torch.Tensor:
        return torch.tensor([0.0, -self.max_turn], dtype=self.dtype, device=self.device)

    @property
    def action_high(self) -> torch.Tensor:
        return torch.tensor([self.max_thrust, self.max_turn], dtype=self.dtype, device=self.device)

    def _state_box(self) -> tuple[torch.Tensor, torch.Tensor]:
        w, s = self.layout.half_width, self.max_speed
        high = torch.tensor([w, w, s, s, math.pi, w, w], dtype=self.dtype)
        return -high, high

    def _make_specs(self) -> None:
        w, s = self.layout.half_width, self.max_speed
        obs_high = torch.tensor([w, w, s, s, 1.0, 1.0, 2 * w, 2 * w], dtype=self.dtype)
        state_low, state_high = self._state_box()
        self._set_box_specs(
            (-obs_high, obs_high), (state_low, state_high), (self.action_low, self.action_high)
        )

    # -- the model ---------------------------------------------------------------------------------

    @staticmethod
    def observation_from_state(state: torch.Tensor) -> torch.Tensor:
        """[..., 7] (p, v, psi, g) -> [..., 8] (p, v, cos psi, sin psi, g - p)."""
        heading = state[..., 4:5]
        return torch.cat([state[..., :4], heading.cos(), heading.sin(), state[..., 5:7] - state[..., :2]], -1)

    def gravity(self, position: torch.Tensor) -> torch.Tensor:
        """[..., 2] -> [..., 2]: sum_i -mu_i (p - c_i) / |p - c_i|^3 (Newton's law of gravitation)."""
        offset = position.unsqueeze(-2) - self._centres.to(position.dtype)
        distance = offset.norm(dim=-1, keepdim=True)
        return -(self._mu.to(position.dtype).unsqueeze(-1) * offset / distance**3).sum(-2)

    def energy(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 7] -> [...]: the specific orbital energy |v|^2 / 2 - sum_i mu_i / |p - c_i|."""
        offset = state[..., None, :2] - self._centres.to(state.dtype)
        potential = -(self._mu.to(state.dtype) / offset.norm(dim=-1)).sum(-1)
        return 0.5 * state[..., 2:4].square().sum(-1) + potential

    def crashed(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 7] -> [...] bool: inside some planet, |p - c_i| <= R_i."""
        offset = state[..., None, :2] - self._centres.to(state.dtype)
        return (offset.norm(dim=-1) <= self._radii.to(state.dtype)).any(-1)

    def left_map(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 7] -> [...] bool: |x| or |y| beyond the map's half-width."""
        return (state[..., :2].abs() > self.layout.half_width).any(-1)

    def at_goal(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 7] -> [...] bool: |p - g| <= goal radius (and |v| <= goal_speed where set)."""
        inside = (state[..., 5:7] - state[..., :2]).norm(dim=-1) <= self.layout.goal_radius
        if self.goal_speed is not None:
            inside = inside & (state[..., 2:4].norm(dim=-1) <= self.goal_speed)
        return inside

    def success(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 7] -> [...] bool: at the goal and not inside a planet."""
        return self.at_goal(state) & ~self.crashed(state)

    def is_terminal(self, state: torch.Tensor) -> torch.Tensor:
        """[..., 7] -> [..., 1] bool: crashed, off the map, or at the goal."""
        return (self.crashed(state) | self.left_map(state) | self.at_goal(state)).unsqueeze(-1)

    def dynamics(self, state: torch.Tensor, action: torch.Tensor):
        """One dt step for any batch: ([..., 7], [..., 2]) -> (state' [..., 7], reward [..., 1]).

        RK4 on (p, v) with the thrust direction psi + omega t exact inside the step (the class
        docstring has the equations and the reward)."""
        low, high = self.action_low.to(state.dtype), self.action_high.to(state.dtype)
        u = torch.maximum(torch.minimum(action.to(state.dtype), high), low)
        thrust, turn = u[..., 0:1], u[..., 1:2]
        p, v, psi0, goal = state[..., 0:2], state[..., 2:4], state[..., 4:5], state[..., 5:7]
        h = self.dt / self.substeps

        def accel(position, t):
            heading = psi0 + turn * t
            return self.gravity(position) + thrust * torch.cat([heading.cos(), heading.sin()], -1)

        t = 0.0
        for _ in range(self.substeps):
            k1p, k1v = v, accel(p, t)
            k2p, k2v = v + 0.5 * h * k1v, accel(p + 0.5 * h * k1p, t + 0.5 * h)
            k3p, k3v = v + 0.5 * h * k2v, accel(p + 0.5 * h * k2p, t + 0.5 * h)
            k4p, k4v = v + h * k3v, accel(p + h * k3p, t + h)
            p = p + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
            v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            t += h
        heading = angle_normalize(psi0 + turn * self.dt)
        next_state = torch.cat([p, v, heading, goal], -1)
        before = (goal - state[..., 0:2]).norm(dim=-1, keepdim=True)
        after = (goal - p).norm(dim=-1, keepdim=True)
        failed = (self.crashed(next_state) | self.left_map(next_state)).unsqueeze(-1)
        reached = self.success(next_state).unsqueeze(-1)
        reward = (
            self.progress * (before - after)
            - self.fuel_cost * thrust * self.dt
            + self.goal_reward * reached.to(state.dtype)
            - self.crash_penalty * failed.to(state.dtype)
        )
        return next_state, reward

    # -- the env -----------------------------------------------------------------------------------

    def _uniform(self, low, high) -> torch.Tensor:
        low = torch.as_tensor(low, dtype=self.dtype, device=self.device)
        high = torch.as_tensor(high, dtype=self.dtype, device=self.device)
        sample = torch.rand(
            (*self.batch_size, low.numel()), generator=self.rng, device=self.device, dtype=self.dtype
        )
        return low + (high - low) * sample

    def _initial_state(self) -> torch.Tensor:
        """p ~ U(start box), v ~ U[-s, s]^2, psi ~ U[-pi, pi), g ~ U(goal box), in that order of draws."""
        layout, s = self.layout, self.layout.start_speed
        position = self._uniform(layout.start_low, layout.start_high)
        velocity = self._uniform((-s, -s), (s, s))
        heading = self._uniform((-math.pi,), (math.pi,))
        goal = self._uniform(layout.goal_low, layout.goal_high)
        return torch.cat([position, velocity, heading, goal], -1)

    def _given_state(self, state: torch.Tensor) -> torch.Tensor:
        return torch.cat([state[..., :4], angle_normalize(state[..., 4:5]), state[..., 5:]], -1)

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
        low, high = self.action_low.to(action.dtype), self.action_high.to(action.dtype)
        slack = 1e-6 * (high - low)
        outside = (action < low - slack) | (action > high + slack)
        if bool(outside.any()):
            raise ConfigError(
                f"action must lie in [0, {self.max_thrust}] x [-{self.max_turn}, {self.max_turn}] (thrust, turn), "
                f"got {action[outside.any(-1)][:3].tolist()} among the copies"
            )
        state, reward = self.dynamics(tensordict.get("state"), action)
        self._last_state = state
        return self._step_output(
            tensordict,
            terminated=self.is_terminal(state),
            observation=self.observation_from_state(state),
            state=state,
            reward=reward,
            is_success=self.success(state).unsqueeze(-1),
        )

    # -- frames ------------------------------------------------------------------------------------

    def render(self, states: torch.Tensor, size: int = VIDEO_SIZE) -> np.ndarray:
        """States [T, 7] -> frames [T, 3, H, W] uint8, ``size`` pixels a side: the planets (grey), the
        goal disc (green), the craft (white, with a red nose along its heading) and its track so far."""
        states = states.detach().reshape(-1, 7).cpu().double().numpy()
        w = self.layout.half_width
        coords = (np.arange(size) + 0.5) / size * 2 * w - w
        xx, yy = np.meshgrid(coords, -coords)
        base = np.full((size, size, 3), (12, 14, 30), dtype=np.uint8)
        for planet in self.layout.planets:
            base[np.hypot(xx - planet.x, yy - planet.y) <= planet.radius] = (150, 130, 110)
        pixel = 2 * w / size
        frames = np.empty((len(states), size, size, 3), dtype=np.uint8)
        track = np.zeros((size, size), dtype=bool)
        for t, (x, y, _, _, psi, gx, gy) in enumerate(states):
            frame = base.copy()
            frame[np.abs(np.hypot(xx - gx, yy - gy) - self.layout.goal_radius) <= pixel] = (60, 200, 90)
            i = int(np.clip((w - y) / pixel, 0, size - 1))
            j = int(np.clip((x + w) / pixel, 0, size - 1))
            track[i, j] = True
            frame[track] = (90, 120, 200)
            craft = max(2.5 * pixel, 0.25)
            frame[np.hypot(xx - x, yy - y) <= craft] = (240, 240, 240)
            nose = np.hypot(xx - (x + 1.8 * craft * math.cos(psi)), yy - (y + 1.8 * craft * math.sin(psi)))
            frame[nose <= 0.7 * craft] = (220, 60, 60)
            frames[t] = frame
        return frames.transpose(0, 3, 1, 2)

    def render_frames(self) -> list[np.ndarray]:
        """One [H, W, 3] uint8 frame per copy of the last reset or step (``render_size`` pixels)."""
        if self.render_size is None:
            raise ConfigError("render_frames needs an env built with render_size (pixels a side)")
        if self._last_state is None:
            raise ConfigError("render_frames needs a reset first")
        states = self._last_state.reshape(-1, 7)
        return [self.render(state, self.render_size)[0].transpose(1, 2, 0) for state in states]
