"""Planning with a known model: Q-iteration and sample-based Q-value iteration with linear FAs.

All routines are batched: ``gamma`` may be a tensor of discounts and ``theta0`` may carry leading
batch dimensions, so a whole discount sweep (or many random initialisations) runs as one tensor
program. Every run reports, per batch member, whether it converged, whether it diverged (a
non-finite parameter or one beyond ``bound``) and at which iteration, never raising.

``dtype`` (default: that of the initial parameters, else torch's default, float32) is the
precision of the computation: the model's probabilities and rewards, the features, the discounts
and the parameters are cast to it. float64 matters where results hinge on ties or on errors below float32's resolution (greedy
steps in the wall maze at small discounts, the gamma = 1 convergence curve below ~1e-5).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from rltorch.errors import ConfigError, check_choice, check_discount, check_positive
from rltorch.mdp import FiniteMDP

SWEEPS = ("in_place", "synchronous")


@dataclass
class PlanningResult:
    """Outcome of a planning run; tensors carry the run's batch shape in front."""

    theta: torch.Tensor
    q: torch.Tensor
    iterations: torch.Tensor
    converged: torch.Tensor
    diverged: torch.Tensor
    diverged_at: torch.Tensor
    history: list[torch.Tensor] = field(default_factory=list)
    history_iterations: list[int] = field(default_factory=list)

    @property
    def values(self) -> torch.Tensor:
        """V(x) = max_u Q(x, u)."""
        return self.q.max(-1).values

    @property
    def policy(self) -> torch.Tensor:
        """h(x) = argmax_u Q(x, u) (deck 000 slide 18)."""
        return self.q.argmax(-1)


def _dtype(dtype, start: torch.Tensor | None = None) -> torch.dtype:
    """``dtype``, else the floating dtype of the initial parameters ``start``, else torch's default."""
    if dtype is None:
        floating = start is not None and torch.is_tensor(start) and start.is_floating_point()
        dtype = start.dtype if floating else torch.get_default_dtype()
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise ConfigError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")
    return dtype


def _discounts(gamma, dtype=None) -> torch.Tensor:
    gamma = torch.as_tensor(gamma, dtype=_dtype(dtype))
    for value in gamma.reshape(-1).tolist():
        check_discount(value)
    return gamma


def _check_budget(tol, max_iterations, bound):
    if int(max_iterations) < 1:
        raise ConfigError(f"max_iterations must be >= 1, got {max_iterations}")
    if float(tol) < 0:
        raise ConfigError(f"tol must be >= 0, got {tol}")
    check_positive(bound, "bound")


class _Monitor:
    """Convergence and divergence bookkeeping for a batch of runs."""

    def __init__(self, batch_shape, tol, bound):
        self.tol, self.bound = float(tol), float(bound)
        self.converged = torch.zeros(batch_shape, dtype=torch.bool)
        self.diverged = torch.zeros(batch_shape, dtype=torch.bool)
        self.diverged_at = torch.full(batch_shape, -1, dtype=torch.long)
        self.iterations = torch.zeros(batch_shape, dtype=torch.long)

    @property
    def active(self):
        return ~(self.converged | self.diverged)

    def step(self, old, new, iteration, reduce_dims):
        """Accept ``new`` where active and finite; returns the parameters to continue with."""
        active = self.active
        finite = torch.isfinite(new).all(reduce_dims) & (new.abs().amax(reduce_dims) <= self.bound)
        blew_up = active & ~finite
        self.diverged |= blew_up
        self.diverged_at = torch.where(blew_up, iteration, self.diverged_at)
        moving = active & finite
        change = (new - old).abs().nan_to_num(float("inf")).amax(reduce_dims)
        self.converged |= moving & (change <= self.tol)
        self.iterations = torch.where(moving, iteration, self.iterations)
        mask = moving.reshape(moving.shape + (1,) * len(reduce_dims))
        return torch.where(mask, new, old)

    def step_members(self, members, old, new, iteration, change):
        """The same for parameters [N, A, b] of the active ``members`` only; ``change`` [b] is
        the largest change of Q they caused."""
        finite = torch.isfinite(new).all(0).all(0) & (new.abs().amax((0, 1)) <= self.bound)
        change = change.nan_to_num(float("inf"))
        blew_up = members[~finite]
        self.diverged[blew_up] = True
        self.diverged_at[blew_up] = iteration
        moving = members[finite]
        self.iterations[moving] = iteration
        self.converged[members[finite & (change <= self.tol)]] = True
        return torch.where(finite, new, old)


def q_iteration(
    mdp: FiniteMDP,
    gamma,
    *,
    tol: float = 1e-10,
    max_iterations: int = 100_000,
    q0: torch.Tensor | None = None,
    bound: float = 1e12,
    dtype: torch.dtype | None = None,
) -> PlanningResult:
    """Q_{l+1}(x, u) = sum_x' P(x, u, x') (R(x, u, x') + gamma max_u' Q_l(x', u')).

    Deck 000 slide 22 (Q-iteration) and deck 001 (value iteration, stochastic transitions), for
    all (x, u) at once and for a batch of discounts. Stops when max |Q_{l+1} - Q_l| <= tol.
    ``dtype`` (default: that of ``q0``, else torch's default) is the precision of Q.
    """
    dtype = _dtype(dtype, q0)
    gamma = _discounts(gamma, dtype)
    _check_budget(tol, max_iterations, bound)
    shape = gamma.shape + (mdp.num_states, mdp.num_actions)
    q = torch.zeros(shape, dtype=dtype) if q0 is None else q0.to(dtype).expand(shape).clone()
    mdp = _cast_model(mdp, dtype)
    monitor = _Monitor(gamma.shape, tol, bound)
    for iteration in range(1, int(max_iterations) + 1):
        q = monitor.step(q, mdp.backup(q.max(-1).values, gamma), iteration, (-2, -1))
        if not monitor.active.any():
            break
    return PlanningResult(q, q, monitor.iterations, monitor.converged, monitor.diverged, monitor.diverged_at)


value_iteration = q_iteration


def _cast_model(mdp: FiniteMDP, dtype: torch.dtype) -> FiniteMDP:
    """The same model with probabilities and rewards in ``dtype`` (itself if they already are)."""
    if mdp.prob.dtype == dtype and mdp.reward.dtype == dtype:
        return mdp
    return dataclasses.replace(mdp, prob=mdp.prob.to(dtype), reward=mdp.reward.to(dtype))


class _SampleModel:
    """The pieces of the model and of Phi that one sample-based sweep touches, precomputed.

    Parameters travel in the layout [N, A, b] (b = active batch members) so that Phi @ theta is
    one (sparse when Phi is) matmul over all actions and members.
    """

    def __init__(self, mdp: FiniteMDP, phi: torch.Tensor, sample_states: torch.Tensor, groups):
        sample = phi[sample_states]
        sparse = bool((sample != 0).float().mean() < 0.25)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
            self.phi_all = phi.to_sparse_csr() if sparse else phi
        self.sample_states = sample_states
        self.next_state = mdp.next_state[sample_states]
        self.prob = mdp.prob[sample_states].unsqueeze(-1)
        self.reward = (mdp.prob[sample_states] * mdp.reward[sample_states]).sum(-1, keepdim=True)
        self.live_prob = self.prob * (~mdp.terminal[self.next_state]).unsqueeze(-1).to(phi.dtype)
        self.groups = [torch.as_tensor(g, dtype=torch.long) for g in groups]
        self.project = []
        for group in self.groups:
            block = sample[:, group].t().contiguous()
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
                self.project.append(block.to_sparse_csr() if sparse else block)
        self.mass_sum = [sample[:, g].sum(0).reshape(-1, 1, 1) for g in self.groups]
        self.mass_sq = [sample[:, g].pow(2).sum(0).reshape(-1, 1, 1) for g in self.groups]

    def q_all(self, theta):
        n, a, b = theta.shape
        return (self.phi_all @ theta.reshape(n, a * b)).reshape(-1, a, b)

    def targets_and_q(self, theta, gamma):
        """y(s, a) over S_0 and Q(s, a) there, both [n, A, b]."""
        q_all = self.q_all(theta)
        values = q_all.max(1).values
        successor = values[self.next_state]
        y = self.reward + gamma * (self.live_prob * successor).sum(2)
        return y, q_all[self.sample_states]

    def projected(self, group_index, residual):
        n, a, b = residual.shape
        out = self.project[group_index] @ residual.reshape(n, a * b)
        return out.reshape(-1, a, b)


def sample_based_q_iteration(
    mdp: FiniteMDP,
    features: torch.Tensor,
    gamma,
    *,
    update: str = "averaging",
    sweep: str = "in_place",
    groups: Sequence[torch.Tensor] | None = None,
    sample_states: torch.Tensor | None = None,
    theta0: torch.Tensor | None = None,
    tol: float = 1e-6,
    max_iterations: int = 20_000,
    bound: float = 1e8,
    callback: Callable[[torch.Tensor], torch.Tensor] | None = None,
    record_every: int = 0,
    dtype: torch.dtype | None = None,
) -> PlanningResult:
    """Sample-based Q-value iteration with a linear approximator Q(s, a) = phi(s)^T theta_a.

    Deck 001 ("Sample-based Dynamic Programming" and the two Q-value iteration slides), with
    y(s, a) = sum_s' P(s, a, s') (R(s, a, s') + gamma max_b phi(s')^T theta_b) over S_0:

    - ``averaging``: T(theta_{i,a}) = sum_s phi_i(s) y(s, a) / sum_s phi_i(s)
      (phi must be normalized for the averaging guarantees; any nonnegative phi runs);
    - ``standard``: T(theta_{i,a}) = sum_s phi_i(s) (y(s, a) - Q_{-i}(s, a)) / sum_s phi_i(s)^2,
      Q_{-i}(s, a) = sum_{j != i} phi_j(s) theta_{j,a}.

    ``sweep="synchronous"`` applies T to all parameters from the same theta (Jacobi);
    ``sweep="in_place"`` updates one feature group at a time, recomputing y and Q from the newest
    parameters before each group (Gauss-Seidel; ``groups`` defaults to one feature per group, and
    a CMAC's tilings are natural groups since a state activates one tile per tiling). The deck's
    maze results for standard DP are reproduced by the in-place sweep: a synchronous standard
    sweep over two overlapping tilings overshoots (every state's two features both jump to fit
    the same residual) and oscillates. ``theta0`` is [..., N, A]; ``gamma`` broadcasts against
    its batch shape. A member has converged when no Q(s, a) moved by more than ``tol`` in an
    iteration, relative to max(1, max |Q|) (parameters may still drift along directions Phi cannot see, e.g. +c on the x
    tiling and -c on the y tiling); members that converged or diverged drop out of the
    computation.
    ``callback(theta)`` -> metric [batch] is recorded every ``record_every`` iterations and at
    the end. ``dtype`` (default: that of ``theta0``, else torch's default) is the precision of
    the whole computation.
    """
    check_choice(update, "update", ("averaging", "standard"))
    check_choice(sweep, "sweep", SWEEPS)
    _check_budget(tol, max_iterations, bound)
    dtype = _dtype(dtype, theta0)
    gamma = _discounts(gamma, dtype)
    if features.ndim != 2 or features.shape[0] != mdp.num_states:
        raise ConfigError(
            f"features must be phi(s) for every state, shape [{mdp.num_states}, N], got {tuple(features.shape)}"
        )
    if (features < 0).any():
        raise ConfigError("features must be nonnegative for sample-based Q-value iteration")
    num_features, num_actions = features.shape[1], mdp.num_actions
    if theta0 is not None and theta0.shape[-2:] != (num_features, num_actions):
        raise ConfigError(
            f"theta0 must end in [num_features={num_features}, num_actions={num_actions}], "
            f"got {tuple(theta0.shape)}"
        )
    batch_shape = torch.broadcast_shapes(gamma.shape, () if theta0 is None else theta0.shape[:-2])
    if sample_states is None:
        sample_states = torch.nonzero(mdp.nonterminal).squeeze(-1)
    if sweep == "synchronous":
        groups = [torch.arange(num_features)]
    elif groups is None:
        groups = [torch.tensor([i]) for i in range(num_features)]
    features = features.to(dtype)
    mdp = _cast_model(mdp, dtype)
    model = _SampleModel(mdp, features, sample_states, groups)
    batch = int(torch.Size(batch_shape).numel())
    gamma_flat = gamma.expand(batch_shape).reshape(batch)
    theta = (
        torch.zeros(batch_shape + (num_features, num_actions), dtype=dtype)
        if theta0 is None
        else theta0.to(dtype).expand(batch_shape + (num_features, num_actions))
    )
    theta = theta.reshape(batch, num_features, num_actions).permute(1, 2, 0).contiguous()

    def by_member(theta_nab):
        return theta_nab.permute(2, 0, 1).reshape(batch_shape + (num_features, num_actions))

    monitor = _Monitor(torch.Size([batch]), tol, bound)
    history, history_iterations = [], []
    iteration = 0
    for iteration in range(1, int(max_iterations) + 1):
        members = torch.nonzero(monitor.active).squeeze(-1)
        current = theta[:, :, members]
        discount = gamma_flat[members]
        new = current.clone()
        for index, group in enumerate(model.groups):
            y, q = model.targets_and_q(new if sweep == "in_place" else current, discount)
            if update == "averaging":
                mass = model.mass_sum[index]
                proposal = model.projected(index, y) / mass.clamp_min(1e-30)
            else:
                mass = model.mass_sq[index]
                proposal = new[group] + model.projected(index, y - q) / mass.clamp_min(1e-30)
            new[group] = torch.where(mass > 0, proposal, new[group])
        scale = model.q_all(new).abs().amax((0, 1)).clamp_min(1.0)
        change = model.q_all(new - current).abs().amax((0, 1)) / scale
        theta[:, :, members] = monitor.step_members(members, current, new, iteration, change)
        if callback is not None and record_every and iteration % int(record_every) == 0:
            history.append(callback(by_member(theta)))
            history_iterations.append(iteration)
        if not monitor.active.any():
            break
    if callback is not None and (not history_iterations or history_iterations[-1] != iteration):
        history.append(callback(by_member(theta)))
        history_iterations.append(iteration)
    theta_out = by_member(theta)
    return PlanningResult(
        theta_out,
        features @ theta_out,
        monitor.iterations.reshape(batch_shape),
        monitor.converged.reshape(batch_shape),
        monitor.diverged.reshape(batch_shape),
        monitor.diverged_at.reshape(batch_shape),
        [h.reshape(batch_shape) for h in history],
        history_iterations,
    )


def greedy_steps_to_goal(
    mdp: FiniteMDP, q: torch.Tensor, max_steps: int = 1000, starts: torch.Tensor | None = None
) -> torch.Tensor:
    """Steps the greedy policy needs from every start to a terminal state, capped at ``max_steps``.

    ``q`` is [..., S, A]; returns [..., n_starts] step counts (deck 001, "maze containing a wall":
    the total over all starts is the figure's y axis). Deterministic models follow the single
    successor; stochastic ones follow the most likely one.
    """
    starts = torch.nonzero(mdp.nonterminal).squeeze(-1) if starts is None else starts
    policy = q.argmax(-1)
    likely = mdp.next_state.gather(-1, mdp.prob.argmax(-1, keepdim=True)).squeeze(-1)
    state = starts.expand(q.shape[:-2] + starts.shape).clone()
    steps = torch.zeros_like(state)
    for _ in range(int(max_steps)):
        running = ~mdp.terminal[state]
        if not running.any():
            break
        action = policy.gather(-1, state)
        state = torch.where(running, likely[state, action], state)
        steps += running.long()
    return steps
