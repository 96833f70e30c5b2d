"""Fuzzy Q-iteration: sample-based averaging Q-iteration with the samples at the cores of a fuzzy grid.

Deck 000 builds it from three slides: Q-iteration (slide 22,
Q_{l+1}(x, u) <- rho(x, u) + gamma max_u' Q_l(f(x, u), u')), the triangular fuzzy partition
phi_1..phi_N (slide 38, :class:`~rltorch.approximators.FuzzyGrid`) with M discrete actions
(slide 37) and the linear parameterization Q(x, u_j) = sum_i phi_i(x) theta_{i,j} (slides 39-40).
Since phi_i(x_j) = [i = j] at the cores x_j, applying the Q-iteration update at the cores and
reading the result off as parameters gives

    theta_{i,u} <- r(x_i, u) + gamma max_u' sum_j phi_j(f(x_i, u)) theta_{j,u'},

the averaging backup of deck 001's sample-based DP with the sample set S_0 = the cores. The
phi_j are nonnegative and sum to one, so the update is a gamma-contraction in the max norm and
converges to its unique fixed point from any theta_0.

A 2-D triangular partition puts every point inside one cell, so f(x_i, u) has at most 4 nonzero
memberships. :func:`fuzzy_q_iteration` evaluates the model once, stores the corner indices and
weights as [N, M, 4] tensors, and each sweep is one gather, one weighted sum and one max over
actions; nothing [N, M, N]-sized is ever built (81 x 81 cores and 9 actions would need 1.5 GB).

Periodic angles: the grids built here span the env's state box [-pi, pi] x [-w, w] with a core
column at both -pi and +pi (the same physical angle). The pendulum dynamics wrap theta into
[-pi, pi), so a state just below +pi interpolates between the last two columns and one just
above -pi between the first two: the two end columns receive the same backup and hold the same
values, which is the periodic partition with one duplicated column (a 21-core axis has 20
distinct angles, spacing 2 pi / 20). States handed to :meth:`FuzzyQResult.q_values` are clamped
to the grid box like :class:`FuzzyGrid` does, so wrap angles first.

``substeps`` = k holds each action for k steps of f (a decision every k Ts, for models whose
sampling time is short against the grid spacing): the decision's reward is
sum_{t<k} gamma^t r_t and its discount gamma^k, so ``gamma`` stays the per-step discount of
the model and the objective is the same discounted return restricted to held actions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torchrl.data import Bounded
from torchrl.envs import EnvBase

from rltorch.approximators import FuzzyGrid
from rltorch.envs.pendulum import DCMotorPendulumEnv, TorchPendulumEnv, angle_normalize
from rltorch.envs.spec import describe_env
from rltorch.errors import ConfigError
from rltorch.planning.dp import PlanningResult, _check_budget, _Monitor

__all__ = [
    "DC_MOTOR_START_SEED",
    "FuzzyBackup",
    "PENDULUM_EVAL_SEED",
    "FuzzyQResult",
    "SwingUpStats",
    "dc_motor_starts",
    "dc_motor_swing_up",
    "fuzzy_backup",
    "fuzzy_memberships",
    "fuzzy_q_iteration",
    "pendulum_twin_returns",
    "pendulum_v1_returns",
]

#: Seed of the Pendulum-v1 evaluation starts (gymnasium seeds episode i with seed + i); used
#: nowhere else in the project, so the starts are unseen by anything that was tuned.
PENDULUM_EVAL_SEED = 31_337
#: Seed of the 100 DC-motor swing-up starts near hanging down.
DC_MOTOR_START_SEED = 4_242

DTYPES = (torch.float32, torch.float64)


def _check_dtype(dtype) -> torch.dtype:
    if dtype not in DTYPES:
        raise ConfigError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
    return dtype


def _check_gamma(gamma) -> float:
    try:
        value = float(gamma)
    except (TypeError, ValueError):
        value = float("nan")
    if not 0.0 <= value < 1.0:
        raise ConfigError(
            f"gamma must be in [0, 1) (fuzzy Q-iteration contracts with factor gamma), got {gamma!r}"
        )
    return value


def _check_substeps(substeps) -> int:
    if isinstance(substeps, bool) or not isinstance(substeps, int | float) or int(substeps) != substeps:
        raise ConfigError(f"substeps must be an integer >= 1 (steps of f per decision), got {substeps!r}")
    if substeps < 1:
        raise ConfigError(f"substeps must be an integer >= 1 (steps of f per decision), got {substeps!r}")
    return int(substeps)


def _dynamics(model) -> Callable:
    """f of an env that declares ``dynamics`` (:mod:`rltorch.envs.spec`), or ``model`` itself."""
    if isinstance(model, EnvBase):
        dynamics = describe_env(model).dynamics
        if dynamics is None:
            raise ConfigError(
                f"model must be an env with dynamics(state, action) -> (next_state, reward) or such a "
                f"callable; env {type(model).__name__} declares none"
            )
        return dynamics
    if not callable(model):
        raise ConfigError(
            "model must be an env with dynamics(state, action) -> (next_state, reward) or such a "
            f"callable, got {type(model).__name__}"
        )
    return model


def _state_bounds(model) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The state box an env declares; None for a bare dynamics callable."""
    state = describe_env(model).state if isinstance(model, EnvBase) else None
    return None if state is None else (state.low, state.high)


def _max_action(model) -> float | None:
    """The bound of an env's one-dimensional continuous action (its action spec); None otherwise."""
    if not isinstance(model, EnvBase):
        return None
    spec = model.full_action_spec_unbatched["action"]
    if not isinstance(spec, Bounded) or not spec.dtype.is_floating_point or spec.space.high.numel() != 1:
        return None
    return float(spec.space.high.reshape(()))


def _build_grid(model, grid) -> FuzzyGrid:
    bounds = _state_bounds(model)
    dims = None if bounds is None else int(torch.as_tensor(bounds[0]).numel())
    if isinstance(grid, FuzzyGrid):
        if dims is not None and grid.in_dim != dims:
            raise ConfigError(
                f"grid must cover the model's {dims} state dimensions, got a FuzzyGrid over {grid.in_dim}"
            )
        return grid
    allowed = (
        "grid must be a FuzzyGrid or the number of cores per state dimension: an int >= 2 or "
        f"{dims if dims else 'one'} such ints"
    )
    if isinstance(grid, bool | str) or not isinstance(grid, int | Sequence | torch.Tensor):
        raise ConfigError(f"{allowed}, got {grid!r}")
    try:
        counts = [grid] * (dims or 1) if isinstance(grid, int) else torch.as_tensor(grid).reshape(-1).tolist()
    except (TypeError, ValueError, RuntimeError):
        raise ConfigError(f"{allowed}, got {grid!r}") from None
    if (
        not counts
        or any(isinstance(c, bool) or int(c) != c or c < 2 for c in counts)
        or (dims is not None and len(counts) != dims)
    ):
        raise ConfigError(f"{allowed}, got {grid!r}")
    if bounds is None:
        raise ConfigError(
            "grid given as core counts needs an env model that declares its state box; pass a FuzzyGrid instead"
        )
    return FuzzyGrid(bounds[0], bounds[1], [int(c) for c in counts])


def _build_actions(model, actions, dtype) -> torch.Tensor:
    allowed = (
        "actions must be an int >= 2 (that many values evenly spaced from -max_action to "
        "+max_action, both included) or a non-empty sequence/tensor of finite action values"
    )
    if isinstance(actions, bool):
        raise ConfigError(f"{allowed}, got {actions!r}")
    if isinstance(actions, int):
        if actions < 2:
            raise ConfigError(f"{allowed}, got {actions!r}")
        high = _max_action(model)
        if high is None:
            raise ConfigError(
                f"actions={actions} needs an env model with one bounded action; pass the action values"
            )
        return torch.linspace(-float(high), float(high), actions, dtype=dtype).unsqueeze(-1)
    try:
        values = torch.as_tensor(actions, dtype=dtype)
    except (TypeError, ValueError, RuntimeError):
        raise ConfigError(f"{allowed}, got {actions!r}") from None
    if values.ndim == 1:
        values = values.unsqueeze(-1)
    if values.ndim != 2 or values.shape[0] == 0 or not bool(torch.isfinite(values).all()):
        raise ConfigError(f"{allowed}, got {actions!r}")
    return values


def fuzzy_memberships(grid: FuzzyGrid, x: torch.Tensor, dtype: torch.dtype | None = None):
    """The nonzero memberships of a :class:`FuzzyGrid` at x, in sparse form.

    Returns ``(index, weight)``, both [..., 2^d]: the flat indices of the 2^d cores of the cell
    holding x (clamped to the grid box) and phi_index(x) there, so
    ``grid(x) == zeros(N).scatter_add(-1, index, weight)``. Per dimension the cell is
    [c_k, c_{k+1}] with k = floor((x_d - low_d) / spacing_d) clipped to 0..n_d - 2 and the hats
    give 1 - s and s, s = (x_d - c_k) / spacing_d; the product over dimensions is the
    membership (deck 000 slide 38), flattened with the first dimension slowest as in FuzzyGrid.
    """
    dtype = x.dtype if dtype is None else dtype
    x = x.to(dtype)
    if x.shape[-1:] != (grid.in_dim,):
        raise ConfigError(f"state must have last dimension {grid.in_dim}, got shape {tuple(x.shape)}")
    low, high = grid.low.to(dtype), grid.high.to(dtype)
    counts = torch.tensor(grid.counts)
    spacing = (high - low) / (counts - 1).to(dtype)
    scaled = (torch.minimum(torch.maximum(x, low), high) - low) / spacing
    cell = torch.minimum(scaled.floor(), (counts - 2).to(dtype)).clamp_min(0)
    frac = (scaled - cell).clamp(0.0, 1.0)
    cell = cell.long()
    index = weight = None
    for d, count in enumerate(grid.counts):
        idx = torch.stack([cell[..., d], cell[..., d] + 1], -1)
        w = torch.stack([1 - frac[..., d], frac[..., d]], -1)
        if index is None:
            index, weight = idx, w
        else:
            index = (index.unsqueeze(-1) * count + idx.unsqueeze(-2)).flatten(-2)
            weight = (weight.unsqueeze(-1) * w.unsqueeze(-2)).flatten(-2)
    return index, weight


def _cores(grid: FuzzyGrid, dtype) -> torch.Tensor:
    low, high = grid.low.to(dtype), grid.high.to(dtype)
    axes = [
        low[d] + (high[d] - low[d]) / (count - 1) * torch.arange(count, dtype=dtype)
        for d, count in enumerate(grid.counts)
    ]
    return torch.cartesian_prod(*axes).reshape(-1, grid.in_dim)


@dataclass(kw_only=True)
class FuzzyQResult(PlanningResult):
    """A converged (or stopped) fuzzy Q-iteration.

    ``theta`` [N, M] (= ``q``: Q at the cores); ``iterations``, ``converged``, ``diverged`` are
    0-d tensors as in :class:`PlanningResult`. ``actions`` [M, a] are the discrete actions,
    ``gamma`` the per-step discount, ``substeps`` the steps of f per decision, ``seconds`` the
    wall time of the whole run (model evaluation included; ``model_seconds`` of it), ``change``
    the last relative change max |theta_new - theta| / max(1, max |theta_new|).
    """

    grid: FuzzyGrid
    actions: torch.Tensor
    gamma: float
    substeps: int
    seconds: float
    model_seconds: float
    change: float

    @property
    def cores(self) -> torch.Tensor:
        """The cores x_i [N, d], the sample states of the backup."""
        return _cores(self.grid, self.theta.dtype)

    def q_values(self, state: torch.Tensor) -> torch.Tensor:
        """Q(x, u_j) = sum_i phi_i(x) theta_{i,j} (deck 000 slide 40): [..., d] -> [..., M]."""
        index, weight = fuzzy_memberships(self.grid, state, self.theta.dtype)
        return (weight.unsqueeze(-1) * self.theta[index]).sum(-2)

    def greedy_index(self, state: torch.Tensor) -> torch.Tensor:
        """h(x) = argmax_j Q(x, u_j) (deck 000 slide 36): [..., d] -> [...] action indices."""
        return self.q_values(state).argmax(-1)

    def greedy_action(self, state: torch.Tensor) -> torch.Tensor:
        """The greedy action values u_{h(x)}: [..., d] -> [..., a]."""
        return self.actions[self.greedy_index(state)]


@dataclass
class FuzzyBackup:
    """The model half of fuzzy Q-iteration, evaluated once: for every core x_i and action u, the
    (at most 4) cores j around f^k(x_i, u) and their memberships phi_j, ``index`` / ``weight``
    [N, M, K], the decision's reward r [N, M] and its discount gamma^k. Calling it is one sweep
    (:meth:`__call__`); :func:`fuzzy_q_iteration` sweeps to convergence, the training app's
    ``algo=fuzzy_q_iteration`` one sweep per update."""

    grid: FuzzyGrid
    actions: torch.Tensor  # [M, a]
    index: torch.Tensor  # [N, M, K] successor cores
    weight: torch.Tensor  # [N, M, K] their memberships (sum to 1)
    reward: torch.Tensor  # [N, M]
    gamma: float
    substeps: int

    @property
    def discount(self) -> float:
        return self.gamma**self.substeps

    def __call__(self, theta: torch.Tensor) -> torch.Tensor:
        """theta_{i,u} <- r(x_i, u) + gamma^k max_u' sum_j phi_j(f^k(x_i, u)) theta_{j,u'}: [N, M] -> [N, M]."""
        q_next = (self.weight.unsqueeze(-1) * theta[self.index]).sum(-2)  # [N, M, K, M'] -> [N, M, M']
        return self.reward + self.discount * q_next.amax(-1)

    @staticmethod
    def change(theta: torch.Tensor, new: torch.Tensor) -> torch.Tensor:
        """The stopping statistic: max |new - theta| / max(1, max |new|)."""
        return (new - theta).abs().amax() / new.abs().amax().clamp_min(1.0)


def fuzzy_backup(
    model,
    grid: FuzzyGrid | int | Sequence[int],
    actions: int | Sequence[float] | torch.Tensor,
    gamma: float,
    *,
    substeps: int = 1,
    dtype: torch.dtype = torch.float32,
) -> FuzzyBackup:
    """Evaluates ``model`` at every core and action (``substeps`` steps of f with the action held)
    and returns the sparse backup (arguments as in :func:`fuzzy_q_iteration`)."""
    grid = _build_grid(model, grid)
    dtype = _check_dtype(dtype)
    gamma = _check_gamma(gamma)
    substeps = _check_substeps(substeps)
    dynamics = _dynamics(model)
    action_values = _build_actions(model, actions, dtype)
    num_cores, num_actions = grid.num_features, action_values.shape[0]
    cores = _cores(grid, dtype)
    state = cores.unsqueeze(1).expand(num_cores, num_actions, grid.in_dim).reshape(-1, grid.in_dim)
    action = (
        action_values.unsqueeze(0).expand(num_cores, *action_values.shape).reshape(-1, action_values.shape[1])
    )
    reward = torch.zeros(state.shape[0], dtype=dtype)
    with torch.no_grad():
        for step in range(substeps):
            state, step_reward = dynamics(state, action)
            if state.shape[-1:] != (grid.in_dim,):
                raise ConfigError(
                    f"model's next state must have last dimension {grid.in_dim} (the grid's), "
                    f"got shape {tuple(state.shape)}"
                )
            reward = reward + gamma**step * step_reward.reshape(-1).to(dtype)
    index, weight = fuzzy_memberships(grid, state.to(dtype), dtype)
    reward = reward.reshape(num_cores, num_actions)
    if not bool(torch.isfinite(reward).all()):
        raise ConfigError("model rewards must be finite at every core and action")
    return FuzzyBackup(
        grid=grid,
        actions=action_values,
        index=index.reshape(num_cores, num_actions, -1),
        weight=weight.reshape(num_cores, num_actions, -1),
        reward=reward,
        gamma=gamma,
        substeps=substeps,
    )


def fuzzy_q_iteration(
    model,
    grid: FuzzyGrid | int | Sequence[int],
    actions: int | Sequence[float] | torch.Tensor,
    gamma: float,
    *,
    tol: float = 1e-6,
    max_iterations: int = 100_000,
    substeps: int = 1,
    theta0: torch.Tensor | None = None,
    dtype: torch.dtype = torch.float32,
    bound: float = 1e12,
) -> FuzzyQResult:
    """Fuzzy Q-iteration on a deterministic model f (deck 000 slides 22 and 38-40).

        theta_{i,u} <- r(x_i, u) + gamma^k max_u' sum_j phi_j(f^k(x_i, u)) theta_{j,u'}

    over all cores x_i and actions u at once (Jacobi sweeps), with r the (discounted, when
    ``substeps`` = k > 1) reward of holding u for k steps and phi the triangular memberships of
    ``grid``. ``model`` is an env that declares ``dynamics(state [..., d], action [..., a]) ->
    (next_state, reward [..., 1])`` (:mod:`rltorch.envs.spec`; :class:`~rltorch.envs.TorchPendulumEnv`,
    :class:`~rltorch.envs.DCMotorPendulumEnv`) or such a callable. ``grid`` is a
    :class:`FuzzyGrid` or the number of cores per dimension over the env's declared state box;
    ``actions`` the action values [M] / [M, a] or a count M >= 2 spread over the env's action
    bounds [-max_action, max_action]. ``theta0`` [N, M] defaults to zeros; the fixed
    point does not depend on it. Stops when the largest change of theta in a sweep, relative to
    max(1, max |theta|), is <= ``tol`` (the criterion of :func:`sample_based_q_iteration`;
    the distance to the fixed point is then at most gamma^k / (1 - gamma^k) times that).
    """
    _check_budget(tol, max_iterations, bound)
    started = time.perf_counter()
    backup = fuzzy_backup(model, grid, actions, gamma, substeps=substeps, dtype=dtype)
    grid, dtype, num_cores, num_actions = backup.grid, backup.reward.dtype, *backup.reward.shape
    if theta0 is not None:
        theta0 = torch.as_tensor(theta0)
        if theta0.shape != (num_cores, num_actions):
            raise ConfigError(
                f"theta0 must have shape [num_cores={num_cores}, num_actions={num_actions}], "
                f"got {tuple(theta0.shape)}"
            )
    model_seconds = time.perf_counter() - started

    theta = torch.zeros(num_cores, num_actions, dtype=dtype) if theta0 is None else theta0.to(dtype).clone()
    monitor = _Monitor(torch.Size([1]), tol, bound)
    member = torch.zeros(1, dtype=torch.long)
    change = torch.tensor(float("inf"))
    with torch.no_grad():
        for iteration in range(1, int(max_iterations) + 1):
            new = backup(theta)
            change = backup.change(theta, new).reshape(1)
            theta = monitor.step_members(
                member, theta.unsqueeze(-1), new.unsqueeze(-1), iteration, change
            ).squeeze(-1)
            if not monitor.active.any():
                break
    seconds = time.perf_counter() - started
    return FuzzyQResult(
        theta,
        theta,
        monitor.iterations.reshape(()),
        monitor.converged.reshape(()),
        monitor.diverged.reshape(()),
        monitor.diverged_at.reshape(()),
        grid=grid,
        actions=backup.actions,
        gamma=backup.gamma,
        substeps=backup.substeps,
        seconds=seconds,
        model_seconds=model_seconds,
        change=float(change.reshape(-1)[0]),
    )


# --------------------------------------------------------------------------------------------
# Evaluation


def _policy(policy) -> Callable[[torch.Tensor], torch.Tensor]:
    """A FuzzyQResult (its greedy action) or a callable state [n, 2] -> action [n, 1]."""
    if isinstance(policy, FuzzyQResult):
        return policy.greedy_action
    if callable(policy):
        return policy
    raise ConfigError(
        f"policy must be a FuzzyQResult or a callable state -> action, got {type(policy).__name__}"
    )


def _decision_every(policy, decision_every) -> int:
    if decision_every is None:
        return policy.substeps if isinstance(policy, FuzzyQResult) else 1
    if isinstance(decision_every, bool) or int(decision_every) != decision_every or decision_every < 1:
        raise ConfigError(f"decision_every must be an integer >= 1, got {decision_every!r}")
    return int(decision_every)


def pendulum_v1_returns(
    policy,
    num_episodes: int = 100,
    *,
    seed: int = PENDULUM_EVAL_SEED,
    decision_every: int | None = None,
) -> torch.Tensor:
    """Undiscounted returns of ``policy`` on gymnasium's own Pendulum-v1: [num_episodes].

    One ``SyncVectorEnv`` of ``num_episodes`` copies reset with ``seed`` (gymnasium seeds copy i
    with seed + i), 200 steps each. The policy sees the state (atan2(sin, cos), thetadot) read
    from the observation and picks a new action every ``decision_every`` steps (default: the
    result's ``substeps``; 1 for a callable).
    """
    import gymnasium as gym
    import numpy as np

    act = _policy(policy)
    every = _decision_every(policy, decision_every)
    if int(num_episodes) < 1:
        raise ConfigError(f"num_episodes must be >= 1, got {num_episodes}")
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * int(num_episodes))
    try:
        obs, _ = envs.reset(seed=int(seed))
        returns = np.zeros(int(num_episodes))
        done = np.zeros(int(num_episodes), dtype=bool)
        action = None
        for step in range(200):
            if step % every == 0:
                state = torch.as_tensor(
                    np.stack([np.arctan2(obs[:, 1], obs[:, 0]), obs[:, 2]], -1), dtype=torch.float64
                )
                with torch.no_grad():
                    action = act(state).reshape(-1, 1).double().numpy().astype(np.float32)
            obs, reward, terminated, truncated, _ = envs.step(action)
            returns += np.where(done, 0.0, reward)
            done |= terminated | truncated
        if not done.all():
            raise RuntimeError("Pendulum-v1 episodes did not truncate at 200 steps")
    finally:
        envs.close()
    return torch.as_tensor(returns)


def pendulum_twin_returns(
    policy,
    num_episodes: int = 100,
    *,
    seed: int = PENDULUM_EVAL_SEED,
    decision_every: int | None = None,
) -> torch.Tensor:
    """The same returns on the torch twin, from the same start states as :func:`pendulum_v1_returns`.

    The physics run in float64 like gymnasium's and the policy sees the state through a float32
    observation as it does there, so the returns match gymnasium's to about 0.02 per episode
    (round-off flips an occasional near-tie of the argmax; tests check it) at a fraction of the
    cost.
    """
    import gymnasium as gym

    act = _policy(policy)
    every = _decision_every(policy, decision_every)
    if int(num_episodes) < 1:
        raise ConfigError(f"num_episodes must be >= 1, got {num_episodes}")
    starts = []
    for i in range(int(num_episodes)):
        env = gym.make("Pendulum-v1")
        env.reset(seed=int(seed) + i)
        starts.append(torch.as_tensor(env.unwrapped.state, dtype=torch.float64))
        env.close()
    twin = TorchPendulumEnv(dtype=torch.float64)
    state = torch.stack(starts)
    state = torch.stack([angle_normalize(state[:, 0]), state[:, 1]], -1)
    returns = torch.zeros(state.shape[0], dtype=torch.float64)
    action = None
    with torch.no_grad():
        for step in range(200):
            if step % every == 0:
                obs = twin.observation_from_state(state).to(torch.float32)
                seen = torch.stack([torch.atan2(obs[:, 1], obs[:, 0]), obs[:, 2]], -1).to(torch.float64)
                action = act(seen).reshape(-1, 1).to(torch.float32).to(torch.float64)
            state, reward = twin.dynamics(state, action)
            returns += reward[:, 0]
    return returns


@dataclass
class SwingUpStats:
    """Swing-up outcome per start: ``success`` [n] bool, ``reach_time`` [n] seconds from which the
    pendulum stayed up to the end (inf where it never settled), ``final_error`` [n] the mean
    |theta| over the episode's last second (the steady-state offset of the greedy closed loop,
    where the averaging bias shows), ``starts`` [n, 2]; ``success_rate`` in [0, 1]."""

    success: torch.Tensor
    reach_time: torch.Tensor
    final_error: torch.Tensor
    starts: torch.Tensor

    @property
    def success_rate(self) -> float:
        return float(self.success.double().mean())


def dc_motor_starts(num_starts: int = 100, seed: int = DC_MOTOR_START_SEED) -> torch.Tensor:
    """Starts near hanging down: theta = pi + U(-0.2, 0.2) (wrapped), thetadot ~ U(-1, 1): [n, 2]."""
    generator = torch.Generator().manual_seed(int(seed))
    sample = 2 * torch.rand(int(num_starts), 2, generator=generator, dtype=torch.float64) - 1
    return torch.stack([angle_normalize(math.pi + 0.2 * sample[:, 0]), sample[:, 1]], -1)


def dc_motor_swing_up(
    policy,
    num_starts: int = 100,
    *,
    seed: int = DC_MOTOR_START_SEED,
    env: DCMotorPendulumEnv | None = None,
    episode_s: float = 5.0,
    reach_s: float = 3.0,
    angle_tol: float = 0.1,
    speed_tol: float = 1.0,
    decision_every: int | None = None,
) -> SwingUpStats:
    """Swing-up success of ``policy`` on the DC-motor pendulum, batched over the starts.

    Success: from some time t <= ``reach_s`` until the end of a ``episode_s`` episode, every
    state has |theta| < ``angle_tol`` and |thetadot| < ``speed_tol`` (the env's own RK4 model,
    float64, ``env.dt`` per step; starts from :func:`dc_motor_starts`).
    """
    env = DCMotorPendulumEnv(dtype=torch.float64) if env is None else env
    act = _policy(policy)
    every = _decision_every(policy, decision_every)
    steps = round(float(episode_s) / env.dt)
    state = dc_motor_starts(num_starts, seed)
    starts = state.clone()
    last_out = torch.full((state.shape[0],), -1, dtype=torch.long)
    tail = max(1, min(steps + 1, round(1.0 / env.dt)))
    final_error = torch.zeros(state.shape[0], dtype=torch.float64)
    action = None
    with torch.no_grad():
        for step in range(steps + 1):
            inside = (state[:, 0].abs() < angle_tol) & (state[:, 1].abs() < speed_tol)
            last_out = torch.where(inside, last_out, torch.full_like(last_out, step))
            if step > steps - tail:
                final_error += state[:, 0].abs().to(torch.float64) / tail
            if step == steps:
                break
            if step % every == 0:
                action = act(state).reshape(-1, 1).to(torch.float64)
            state, _ = env.dynamics(state, action)
    reach_step = last_out + 1
    settled = reach_step <= steps
    reach_time = torch.where(
        settled, reach_step.double() * env.dt, torch.full_like(reach_step.double(), math.inf)
    )
    success = reach_time <= float(reach_s) + 1e-9
    return SwingUpStats(success, reach_time, final_error, starts)
