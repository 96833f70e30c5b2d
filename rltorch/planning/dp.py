"""Planning with a known model: Q-iteration and sample-based Q-value iteration with linear FAs.

All routines are batched: ``gamma`` may be a tensor of discounts and ``theta0`` may carry leading
batch dimensions, so a whole discount sweep (or many random initialisations) runs as one tensor
program. Every run reports, per batch member, whether it converged, whether it diverged (a
non-finite parameter or one beyond ``bound``) and at which iteration, never raising.
"""

from __future__ import annotations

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


def _discounts(gamma) -> torch.Tensor:
    gamma = torch.as_tensor(gamma, dtype=torch.get_default_dtype())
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


def q_iteration(mdp: FiniteMDP, gamma, *, tol: float = 1e-10, max_iterations: int = 100_000,
                q0: torch.Tensor | None = None, bound: float = 1e12) -> PlanningResult:
    """Q_{l+1}(x, u) = sum_x' P(x, u, x') (R(x, u, x') + gamma max_u' Q_l(x', u')).

    Deck 000 slide 22 (Q-iteration) and deck 001 (value iteration, stochastic transitions), for
    all (x, u) at once and for a batch of discounts. Stops when max |Q_{l+1} - Q_l| <= tol.
    """
    gamma = _discounts(gamma)
    _check_budget(tol, max_iterations, bound)
    shape = gamma.shape + (mdp.num_states, mdp.num_actions)
    q = torch.zeros(shape) if q0 is None else q0.expand(shape).clone()
    monitor = _Monitor(gamma.shape, tol, bound)
    for iteration in range(1, int(max_iterations) + 1):
        q = monitor.step(q, mdp.backup(q.max(-1).values, gamma), iteration, (-2, -1))
        if not monitor.active.any():
            break
    return PlanningResult(q, q, monitor.iterations, monitor.converged, monitor.diverged,
                          monitor.diverged_at)


value_iteration = q_iteration


class _LinearFeatures:
    """Phi [S, N] held densely or as CSR, with matmuls that take parameters as [N, columns]."""

    def __init__(self, phi: torch.Tensor, rows: torch.Tensor):
        self.dense = phi
        sample = phi[rows]
        self.sparse = (sample != 0).float().mean() < 0.25
        self.all = phi.to_sparse_csr() if self.sparse else phi
        self.sample_t = sample.t().contiguous()
        if self.sparse:
            self.sample_t = self.sample_t.to_sparse_csr()
        self.sample = sample
        self.column_sum = sample.sum(0)
        self.column_sq = sample.pow(2).sum(0)

    def q_all(self, theta_flat):
        return self.all @ theta_flat

    def project(self, residual_flat, columns=None):
        if columns is None:
            return self.sample_t @ residual_flat
        return self.sample[:, columns].t() @ residual_flat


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
    its batch shape. ``callback(theta)`` -> metric [batch] is recorded every ``record_every``
    iterations (and at the end).
    """
    check_choice(update, "update", ("averaging", "standard"))
    check_choice(sweep, "sweep", SWEEPS)
    _check_budget(tol, max_iterations, bound)
    gamma = _discounts(gamma)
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
    groups = [torch.arange(num_features)] if sweep == "synchronous" else (
        [torch.tensor([i]) for i in range(num_features)] if groups is None else [torch.as_tensor(g) for g in groups])
    phi = _LinearFeatures(features.to(torch.get_default_dtype()), sample_states)
    batch = int(torch.Size(batch_shape).numel())
    gamma_flat = gamma.expand(batch_shape).reshape(batch)
    theta = torch.zeros(batch_shape + (num_features, num_actions)) if theta0 is None \
        else theta0.expand(batch_shape + (num_features, num_actions)).clone()
    theta = theta.reshape(batch, num_features, num_actions).permute(1, 2, 0).reshape(num_features, -1)

    def targets_and_q(theta_flat):
        q_all = phi.q_all(theta_flat).reshape(mdp.num_states, num_actions, batch)
        y = mdp.backup(q_all.max(1).values.t(), gamma_flat)
        y = y[:, sample_states].permute(1, 2, 0).reshape(len(sample_states), -1)
        return y, q_all[sample_states].reshape(len(sample_states), -1)

    def unflatten(theta_flat):
        return theta_flat.reshape(num_features, num_actions, batch).permute(2, 0, 1).reshape(
            batch_shape + (num_features, num_actions))

    monitor = _Monitor(torch.Size([batch]), tol, bound)
    history, history_iterations = [], []
    for iteration in range(1, int(max_iterations) + 1):
        new = theta.clone()
        for group in groups:
            y, q = targets_and_q(new if sweep == "in_place" else theta)
            if update == "averaging":
                mass = phi.column_sum[group].unsqueeze(-1)
                proposal = phi.project(y, group if len(groups) > 1 else None) / mass.clamp_min(1e-30)
            else:
                mass = phi.column_sq[group].unsqueeze(-1)
                step = phi.project(y - q, group if len(groups) > 1 else None) / mass.clamp_min(1e-30)
                proposal = (theta if sweep == "synchronous" else new)[group] + step
            new[group] = torch.where(mass > 0, proposal, new[group])
        theta = monitor.step(_by_member(theta, num_actions), _by_member(new, num_actions),
                             iteration, (-2, -1)).permute(1, 2, 0).reshape(num_features, -1)
        if callback is not None and record_every and iteration % int(record_every) == 0:
            history.append(callback(unflatten(theta)))
            history_iterations.append(iteration)
        if not monitor.active.any():
            break
    if callback is not None and (not history_iterations or history_iterations[-1] != iteration):
        history.append(callback(unflatten(theta)))
        history_iterations.append(iteration)
    theta_out = unflatten(theta)
    q_out = features @ theta_out
    return PlanningResult(
        theta_out, q_out, monitor.iterations.reshape(batch_shape), monitor.converged.reshape(batch_shape),
        monitor.diverged.reshape(batch_shape), monitor.diverged_at.reshape(batch_shape),
        [h.reshape(batch_shape) for h in history], history_iterations,
    )


def _by_member(theta_flat: torch.Tensor, num_actions: int) -> torch.Tensor:
    """[N, A * B] (the matmul layout) -> [B, N, A]."""
    return theta_flat.reshape(theta_flat.shape[0], num_actions, -1).permute(2, 0, 1)


def greedy_steps_to_goal(mdp: FiniteMDP, q: torch.Tensor, max_steps: int = 1000,
                         starts: torch.Tensor | None = None) -> torch.Tensor:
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
