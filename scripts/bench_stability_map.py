"""Benchmark: the stability map of standard vs averaging Q-networks on the torch pendulum (issue 10 §3).

    python scripts/bench_stability_map.py            # full grid: 504 cells x 3 seeds (1,512 networks), 24 min
    python scripts/bench_stability_map.py --quick    # 96 cells x 2 seeds, 1,000 updates, about 80 s
    python scripts/bench_stability_map.py --seeds 0 1 2 --updates 3000 --out results/stability_map

Deck 001 ("Averaging RL with linear FAs", "Divergence of Q-learning with FAs") claims that
averaging RL never diverges, while standard RL with function approximators can. This script maps
both rules over optimizer x learning rate (SGD 0.01 / 0.1 / 1, Adam 1e-4 .. 1e-1), target network
(none; soft, Polyak tau = 0.01; hard, a copy every 100 updates), initial head scale (0.01, 1, 100,
1000), discount (0.9, 0.99, 0.999) and seeds.

Setting. The deck's setting is sample-based DP / Q-learning with a function approximator, and
divergence is a property of the update rule, not of exploration. So every network learns from the
same kind of data, an endless uniform replay: each update draws a fresh minibatch of 64
transitions (x, u, r, x') with x uniform over the pendulum's state box (theta in [-pi, pi],
thetadot in [-8, 8]), u uniform over 5 torques ``action_grid(-2, 2, 5)`` and (x', r) from
``TorchPendulumEnv.dynamics`` (Pendulum-v1's physics). Seed s fixes the data stream and the
initial network, shared by every cell (common random numbers): cells differ only in their
settings.

Networks. ``LinearQ(MLPFeatures(3, (64, 64), tanh), 5)``, Q(x, u_j) = phi(x)^T theta_j, on the
observation (cos theta, sin theta, thetadot):

- standard: phi = tanh of the last layer; loss 1/2 (y - Q(x, a))^2 on all parameters (deck 000
  slide 41, ``standard_loss``);
- averaging: phi = w(x) = softmax(z(x) / 0.1), nonnegative and summing to 1; the head minimises
  1/2 sum_i w_i(x) (y - theta_{i,a})^2 (deck 001's averaging Q-learning, ``averaging_loss``) and the
  trunk follows ``ApproxQLoss``'s ``trunk`` mode (``--trunk``, default ``standard``: the trunk fits
  1/2 (y - w^T theta.detach())^2; the library default and the averaging_mlp experiment's choice).

y = r + gamma max_u' Q_target(x', u') (``td_target``, ``bootstrap_value``; the pendulum never
terminates). Both losses are means over the minibatch, exactly as ``ApproxQLoss(reduction="mean")``
(a test checks three batched updates against it). One optimizer moves all parameters of a run.
The init scale s is the half-width of the head: theta_0 ~ U[-s, s] (``LinearQ(init="uniform")``);
the trunk keeps PyTorch's default init, identical for a seed across scales and rules.

Batching. The networks of one (rule, optimizer) group are one ensemble: ``stack_module_state``
stacks their parameters with a leading member dimension E and ``vmap(functional_call(...))`` runs
the library's own modules on [E, B, ...]; learning rate, gamma, target kind and init differ per
member as [E] tensors. SGD and Adam are written batched over members (per-member learning rate;
Adam's state is per element, so this is torch.optim.Adam per member, defaults betas (0.9, 0.999),
eps 1e-8). One update of all 1,512 networks costs about 0.47 s on one thread: the full grid ran in
1,422 s (24 min), --quick in 81 s, on one thread of a 2-core machine shared with another job.

Divergence rule. A run diverged at the first update after which a parameter or its loss is not
finite, or max|theta| > 1e6 r_max / (1 - gamma), r_max = 16.27 the largest |reward| on the state
box (pi^2 + 0.1 * 8^2 + 0.001 * 2^2). It is then frozen (zeroed and no longer updated). The
averaging theory: with SGD, lr <= 1 and normalised w, each step moves theta_{i,a} to a convex
combination of itself and targets, so max|theta| <= B = max(max|theta_0|, r_max / (1 - gamma)) at
every update; the table reports the largest max|theta| over the run against B. Adam's per-step size
is not the SGD step, so there the bound is not guaranteed (but Adam moves a parameter by at most a
few lr per update, so in 3,000 updates it cannot reach the 1e6 threshold either: with Adam only a
non-finite value counts, and the peak against B shows any drift).

Evaluation: the greedy policy of each non-diverged network on the torch pendulum, from 10 fixed
starts (Pendulum-v1's reset distribution, seed ``EVAL_SEED``, never used in training), 200 steps,
mean undiscounted return (about -150 is good; zero torque scores -1,310 from these starts).

Outputs under ``--out`` (default results/stability_map, results/stability_map/quick with --quick):
stability_map.md (printed too), divergence.png and return.png (per target kind, standard | averaging,
rows optimizer / lr, columns init scale x gamma) and runs.json (one entry per network).
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from rltorch.approximators import LinearQ, MLPFeatures, action_grid  # noqa: E402
from rltorch.choices import TRUNK_MODES  # noqa: E402
from rltorch.envs import TorchPendulumEnv  # noqa: E402
from rltorch.objectives.functional import (  # noqa: E402
    averaging_loss,
    bootstrap_value,
    standard_loss,
    td_target,
)

RULES = ("standard", "averaging")
TARGET_KINDS = ("none", "soft", "hard")
FULL_GRID = {
    "learning_rates": {"sgd": (0.01, 0.1, 1.0), "adam": (1e-4, 1e-3, 1e-2, 1e-1)},
    "targets": TARGET_KINDS,
    "init_scales": (0.01, 1.0, 100.0, 1000.0),
    "gammas": (0.9, 0.99, 0.999),
}
QUICK_GRID = {
    "learning_rates": {"sgd": (0.01, 1.0), "adam": (1e-3, 1e-1)},
    "targets": TARGET_KINDS,
    "init_scales": (1.0, 1000.0),
    "gammas": (0.9, 0.99),
}
UPDATES, QUICK_UPDATES = 3000, 1000
SEEDS, QUICK_SEEDS = (0, 1, 2), (0, 1)

ACTIONS = action_grid(-2.0, 2.0, 5)
HIDDEN = (64, 64)
ACTIVATION = "tanh"
SOFTMAX_TEMPERATURE = 0.1
BATCH_SIZE = 64
SOFT_TAU = 0.01
HARD_PERIOD = 100
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
DIVERGENCE_FACTOR = 1e6
EVAL_STARTS = 10
EVAL_STEPS = 200
EVAL_SEED = 8_675_309
DATA_SEED_OFFSET = 1_000_003
PENDULUM = TorchPendulumEnv()


def pendulum_r_max() -> float:
    """max |r| over the state box and the torques: the cost at the box corner with |u| = 2."""
    corner = PENDULUM.state_bounds.high.reshape(1, 2)
    return float(-PENDULUM.dynamics(corner, ACTIONS[-1:])[1])


R_MAX = pendulum_r_max()


@dataclass(frozen=True)
class Cell:
    """One point of the grid: a rule and its settings (every seed of a cell shares them)."""

    rule: str
    optimizer: str
    lr: float
    target: str
    init_scale: float
    gamma: float

    @property
    def value_bound(self) -> float:
        """r_max / (1 - gamma): the largest |Q*| (deck 000 slide 12)."""
        return R_MAX / (1.0 - self.gamma)

    @property
    def divergence_threshold(self) -> float:
        return DIVERGENCE_FACTOR * self.value_bound


def grid_cells(grid: dict) -> list[Cell]:
    """Every (rule, optimizer, lr, target, init scale, gamma) of a grid, rules outermost."""
    return [
        Cell(rule, optimizer, lr, target, scale, gamma)
        for rule in RULES
        for optimizer, rates in grid["learning_rates"].items()
        for lr in rates
        for target in grid["targets"]
        for scale in grid["init_scales"]
        for gamma in grid["gammas"]
    ]


def make_q_network(rule: str, init_scale: float, seed: int) -> LinearQ:
    """The network of one run: LinearQ on a 2 x 64 tanh trunk (softmax output for averaging)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        trunk = MLPFeatures(
            3,
            HIDDEN,
            activation=ACTIVATION,
            output="softmax" if rule == "averaging" else None,
            temperature=SOFTMAX_TEMPERATURE,
        )
        return LinearQ(trunk, len(ACTIONS), init="uniform", init_low=-init_scale, init_high=init_scale)


@dataclass
class Transitions:
    """A minibatch per seed: state [S, B, 2], action [S, B], reward [S, B], next_state [S, B, 2]."""

    state: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_state: torch.Tensor


class UniformReplay:
    """Endless uniform replay: x ~ U(state box), a ~ U{0..M-1}, (x', r) = f(x, u_a), per seed."""

    def __init__(self, seeds, batch_size: int = BATCH_SIZE):
        self.generators = [torch.Generator().manual_seed(DATA_SEED_OFFSET + int(s)) for s in seeds]
        self.batch_size = int(batch_size)
        self.low, self.high = PENDULUM.state_bounds

    def sample(self) -> Transitions:
        draws = [
            (
                torch.rand(self.batch_size, 2, generator=g),
                torch.randint(len(ACTIONS), (self.batch_size,), generator=g),
            )
            for g in self.generators
        ]
        state = self.low + (self.high - self.low) * torch.stack([u for u, _ in draws])
        action = torch.stack([a for _, a in draws])
        next_state, reward = PENDULUM.dynamics(state, ACTIONS[action])
        return Transitions(state, action, reward.squeeze(-1), next_state)


class _FeaturesAndQ(nn.Module):
    """(phi(x), Q(x, .)) of one LinearQ from one functional call (vmapped over the members)."""

    def __init__(self, q: LinearQ):
        super().__init__()
        self.q = q

    def forward(self, observation):
        phi = self.q.features(observation)
        return phi, self.q.head(phi)


class BatchedAdam:
    """torch.optim.Adam per member with a per-member learning rate lr [E]:
    m <- b1 m + (1 - b1) g, v <- b2 v + (1 - b2) g^2, p <- p - lr / (1 - b1^t) m / (sqrt(v / (1 - b2^t)) + eps)."""

    def __init__(self, params: dict[str, torch.Tensor]):
        self.first = {k: torch.zeros_like(p) for k, p in params.items()}
        self.second = {k: torch.zeros_like(p) for k, p in params.items()}
        self.steps = 0

    def step(self, params, grads, lr: torch.Tensor) -> None:
        self.steps += 1
        beta1, beta2 = ADAM_BETAS
        correction1, correction2 = 1 - beta1**self.steps, 1 - beta2**self.steps
        for name, param in params.items():
            grad, first, second = grads[name], self.first[name], self.second[name]
            first.lerp_(grad, 1 - beta1)
            second.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            denom = (second.sqrt() / math.sqrt(correction2)).add_(ADAM_EPS)
            param.sub_(_per_member(lr / correction1, param) * first / denom)

    def reset(self, members: torch.Tensor) -> None:
        for state in (self.first, self.second):
            for tensor in state.values():
                tensor[members] = 0.0


class BatchedSGD:
    """p <- p - lr g per member, lr [E]."""

    def __init__(self, params):
        pass

    def step(self, params, grads, lr: torch.Tensor) -> None:
        for name, param in params.items():
            param.sub_(_per_member(lr, param) * grads[name])

    def reset(self, members: torch.Tensor) -> None:
        pass


OPTIMIZERS = {"sgd": BatchedSGD, "adam": BatchedAdam}


def _per_member(values: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return values.reshape((-1,) + (1,) * (like.dim() - 1))


class QEnsemble:
    """The networks of one (rule, optimizer) group, one per (cell, seed), trained as one ensemble."""

    def __init__(self, members: list[tuple[Cell, int]], seeds, trunk: str = "standard"):
        if trunk not in TRUNK_MODES:
            raise ValueError(f"trunk must be one of {TRUNK_MODES}, got {trunk!r}")
        rules = {cell.rule for cell, _ in members}
        optimizers = {cell.optimizer for cell, _ in members}
        if len(rules) != 1 or len(optimizers) != 1:
            raise ValueError(f"one ensemble holds one rule and one optimizer, got {rules} x {optimizers}")
        self.members, self.trunk = members, trunk
        self.rule, self.optimizer_name = rules.pop(), optimizers.pop()
        seeds = list(seeds)
        networks = {}
        for cell, seed in members:
            key = (cell.init_scale, seed)
            if key not in networks:
                networks[key] = _FeaturesAndQ(make_q_network(self.rule, cell.init_scale, seed))
        self.prototype = copy.deepcopy(next(iter(networks.values()))).to("meta")
        stacked, _ = stack_module_state([networks[(cell.init_scale, seed)] for cell, seed in members])
        self.params = {k: v.detach().clone() for k, v in stacked.items()}
        self.target_params = {k: v.clone() for k, v in self.params.items()}
        self.seed_index = torch.tensor([seeds.index(seed) for _, seed in members])
        self.lr = torch.tensor([cell.lr for cell, _ in members])
        self.gamma = torch.tensor([cell.gamma for cell, _ in members])
        self.threshold = torch.tensor([cell.divergence_threshold for cell, _ in members])
        self.soft_tau = torch.tensor([SOFT_TAU if cell.target == "soft" else 0.0 for cell, _ in members])
        self.copy_period = torch.tensor(
            [{"none": 1, "hard": HARD_PERIOD, "soft": 0}[cell.target] for cell, _ in members]
        )
        self.optimizer = OPTIMIZERS[self.optimizer_name](self.params)
        self.updates = 0
        self.active = torch.ones(len(members), dtype=torch.bool)
        self.diverged_at = torch.full((len(members),), -1)
        self.theta_initial = self.params["q.theta"].abs().amax((1, 2))
        self.theta_peak = self.theta_initial.clone()
        self._forward = vmap(lambda p, obs: functional_call(self.prototype, p, (obs,)))

    def __len__(self) -> int:
        return len(self.members)

    def q_values(self, params, state: torch.Tensor):
        """(phi [E, ..., N], Q [E, ..., M]) of every member on its states [E, ..., 2]."""
        return self._forward(params, PENDULUM.observation_from_state(state))

    def member_losses(self, batch: Transitions) -> torch.Tensor:
        """Each member's minibatch mean of its rule's loss (ApproxQLoss, reduction "mean"): [E]."""
        pick = self.seed_index
        state, action = batch.state[pick], batch.action[pick]
        with torch.no_grad():
            _, next_q = self.q_values(self.target_params, batch.next_state[pick])
            terminated = torch.zeros_like(action, dtype=torch.bool)
            target = td_target(batch.reward[pick], bootstrap_value(next_q), terminated, self.gamma[:, None])
        phi, q = self.q_values(self.params, state)
        q_taken = q.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        if self.rule == "standard":
            return standard_loss(q_taken, target).mean(-1)
        theta = self.params["q.theta"]
        theta_taken = theta.transpose(1, 2).gather(1, action.unsqueeze(-1).expand(-1, -1, theta.shape[1]))
        loss = averaging_loss(phi if self.trunk == "averaging" else phi.detach(), theta_taken, target)
        if self.trunk == "standard":
            loss = loss + standard_loss((phi * theta_taken.detach()).sum(-1), target)
        return loss.mean(-1)

    def update(self, batch: Transitions) -> None:
        """One optimizer step per member, then the divergence check and the target update."""
        for param in self.params.values():
            param.requires_grad_(True)
        losses = self.member_losses(batch)
        params = list(self.params.values())
        grads = torch.autograd.grad(losses.sum(), params, allow_unused=True, materialize_grads=True)
        grads = dict(zip(self.params, grads))
        with torch.no_grad():
            for param in self.params.values():
                param.requires_grad_(False)
            self.optimizer.step(self.params, grads, self.lr * self.active)
            self.updates += 1
            self._check_divergence(losses.detach())
            self._update_targets()

    def _check_divergence(self, losses: torch.Tensor) -> None:
        finite = torch.isfinite(losses)
        for param in self.params.values():
            finite &= torch.isfinite(param).flatten(1).all(1)
        theta_max = self.params["q.theta"].abs().amax((1, 2)).nan_to_num(math.inf)
        self.theta_peak = torch.maximum(self.theta_peak, torch.where(self.active, theta_max, 0.0))
        newly = self.active & (~finite | (theta_max > self.threshold))
        if newly.any():
            self.diverged_at[newly] = self.updates
            self.active &= ~newly
            for tensor in itertools.chain(self.params.values(), self.target_params.values()):
                tensor[newly] = 0.0
            self.optimizer.reset(newly)

    def _update_targets(self) -> None:
        """none: target = online after every update; hard: a copy every K updates; soft: Polyak tau."""
        period = self.copy_period
        copy_now = (period > 0) & (self.updates % period.clamp_min(1) == 0)
        for name, online in self.params.items():
            target = self.target_params[name]
            soft = target.lerp(online, _per_member(self.soft_tau, online))
            target.copy_(torch.where(_per_member(copy_now, online), online, soft))

    @torch.no_grad()
    def greedy_returns(self, starts: torch.Tensor) -> torch.Tensor:
        """Mean undiscounted 200-step return of each member's greedy policy from ``starts`` [n, 2]: [E]."""
        state = starts.expand(len(self), *starts.shape).clone()
        total = torch.zeros(len(self))
        for _ in range(EVAL_STEPS):
            _, q = self.q_values(self.params, state)
            state, reward = PENDULUM.dynamics(state, ACTIONS[q.argmax(-1)])
            total += reward.squeeze(-1).mean(-1)
        return torch.where(self.active, total, math.nan)


def evaluation_starts() -> torch.Tensor:
    """The 10 start states of every evaluation: Pendulum-v1's reset distribution, seed EVAL_SEED."""
    return TorchPendulumEnv(batch_size=(EVAL_STARTS,), seed=EVAL_SEED).reset()["state"]


def zero_torque_return(starts: torch.Tensor) -> float:
    state, total = starts.clone(), 0.0
    for _ in range(EVAL_STEPS):
        state, reward = PENDULUM.dynamics(state, torch.zeros(state.shape[0], 1))
        total += float(reward.mean())
    return total


def run_group(members, seeds, updates: int, trunk: str = "standard") -> list[dict]:
    """Train one (rule, optimizer) ensemble for ``updates`` updates; one result dict per member."""
    if any(seed == EVAL_SEED for seed in seeds):
        raise ValueError(f"seed {EVAL_SEED} is reserved for the evaluation starts")
    ensemble = QEnsemble(members, seeds, trunk)
    replay = UniformReplay(seeds)
    for _ in range(int(updates)):
        ensemble.update(replay.sample())
    returns = ensemble.greedy_returns(evaluation_starts())
    final_theta = ensemble.params["q.theta"].abs().amax((1, 2))
    results = []
    for i, (cell, seed) in enumerate(members):
        diverged = not bool(ensemble.active[i])
        results.append(
            {
                **asdict(cell),
                "seed": seed,
                "diverged": diverged,
                "diverged_at": int(ensemble.diverged_at[i]) if diverged else None,
                "theta_initial": float(ensemble.theta_initial[i]),
                "theta_peak": None if diverged else float(ensemble.theta_peak[i]),
                "theta_final": None if diverged else float(final_theta[i]),
                "bound": max(float(ensemble.theta_initial[i]), cell.value_bound),
                "return": None if diverged else float(returns[i]),
            }
        )
    return results


def run_grid(cells: list[Cell], seeds, updates: int, trunk: str = "standard", log=print) -> tuple[list, dict]:
    """Every cell x seed, one ensemble per (rule, optimizer); returns the runs and seconds per group."""
    runs, seconds = [], {}
    for rule, optimizer in itertools.product(RULES, OPTIMIZERS):
        members = [(c, s) for c in cells if (c.rule, c.optimizer) == (rule, optimizer) for s in seeds]
        if not members:
            continue
        start = time.perf_counter()
        runs += run_group(members, seeds, updates, trunk)
        seconds[f"{rule}/{optimizer}"] = time.perf_counter() - start
        log(f"{rule:9s} {optimizer:4s}: {len(members):4d} networks, {seconds[f'{rule}/{optimizer}']:.1f} s")
    return runs, seconds


@dataclass
class CellSummary:
    cell: Cell
    runs: int
    diverged: int
    theta_peak: float | None
    bound: float
    within_bound: int
    return_mean: float | None
    finite_runs: int

    @property
    def diverged_fraction(self) -> float:
        return self.diverged / self.runs


def summarize(cells: list[Cell], runs: list[dict]) -> list[CellSummary]:
    """Per cell: diverged runs, the largest max|theta| of the finite runs against B, mean return."""
    by_cell: dict[Cell, list[dict]] = {}
    for run in runs:
        by_cell.setdefault(Cell(*(run[k] for k in Cell.__dataclass_fields__)), []).append(run)
    summaries = []
    for cell in cells:
        cell_runs = by_cell[cell]
        finite = [r for r in cell_runs if not r["diverged"]]
        summaries.append(
            CellSummary(
                cell=cell,
                runs=len(cell_runs),
                diverged=len(cell_runs) - len(finite),
                theta_peak=max((r["theta_peak"] for r in finite), default=None),
                bound=max(r["bound"] for r in cell_runs),
                within_bound=sum(r["theta_peak"] <= r["bound"] * (1 + 1e-5) for r in finite),
                return_mean=sum(r["return"] for r in finite) / len(finite) if finite else None,
                finite_runs=len(finite),
            )
        )
    return summaries


def _number(value: float | None, spec: str = ".3g") -> str:
    return "-" if value is None else format(value, spec)


def cell_table(summaries: list[CellSummary]) -> str:
    """The Markdown table: one row per cell."""
    lines = [
        "| rule | optimizer | lr | target | init scale | gamma | diverged | max\\|theta\\| (peak) | bound B "
        "| peak <= B | return (finite runs) |",
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in summaries:
        c = s.cell
        ret = "-" if s.return_mean is None else f"{s.return_mean:.0f} ({s.finite_runs})"
        lines.append(
            f"| {c.rule} | {c.optimizer} | {c.lr:g} | {c.target} | {c.init_scale:g} | {c.gamma:g} "
            f"| {s.diverged}/{s.runs} | {_number(s.theta_peak)} | {s.bound:.3g} "
            f"| {s.within_bound}/{s.finite_runs} | {ret} |"
        )
    return "\n".join(lines)


def _group_rows(summaries: list[CellSummary]):
    groups: dict[tuple, list[CellSummary]] = {}
    for s in summaries:
        groups.setdefault((s.cell.rule, s.cell.optimizer, s.cell.lr), []).append(s)
    return groups


def summary_table(summaries: list[CellSummary]) -> str:
    """Per rule x optimizer x lr: diverged runs, cells with a divergence, bound held, returns."""
    lines = [
        "| rule | optimizer | lr | diverged runs | cells with a divergence | finite runs with peak <= B "
        "| best cell return | median cell return |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for (rule, optimizer, lr), group in _group_rows(summaries).items():
        returns = sorted(s.return_mean for s in group if s.return_mean is not None)
        median = returns[len(returns) // 2] if returns else None
        lines.append(
            f"| {rule} | {optimizer} | {lr:g} | {sum(s.diverged for s in group)}/{sum(s.runs for s in group)} "
            f"| {sum(s.diverged > 0 for s in group)}/{len(group)} "
            f"| {sum(s.within_bound for s in group)}/{sum(s.finite_runs for s in group)} "
            f"| {_number(max(returns) if returns else None, '.0f')} | {_number(median, '.0f')} |"
        )
    return "\n".join(lines)


def findings(summaries: list[CellSummary], zero_torque: float) -> list[str]:
    """The claim, checked: where standard diverged, whether averaging did, and the bound."""
    lines = []
    for rule in RULES:
        rows = [s for s in summaries if s.cell.rule == rule]
        runs, diverged = sum(s.runs for s in rows), sum(s.diverged for s in rows)
        cells = [s for s in rows if s.diverged]
        lines.append(f"- {rule}: {diverged}/{runs} runs diverged, in {len(cells)}/{len(rows)} cells.")
    for optimizer in OPTIMIZERS:
        rows = [s for s in summaries if s.cell.rule == "averaging" and s.cell.optimizer == optimizer]
        if rows:
            held, finite = sum(s.within_bound for s in rows), sum(s.finite_runs for s in rows)
            guarantee = "guaranteed for lr <= 1" if optimizer == "sgd" else "not guaranteed"
            lines.append(
                f"- averaging + {optimizer} ({guarantee}): max|theta| <= B at every update in {held}/{finite} "
                f"finite runs."
            )
    pairs = {}
    for s in summaries:
        c = s.cell
        pairs.setdefault((c.optimizer, c.lr, c.target, c.init_scale, c.gamma), {})[c.rule] = s
    both = [p for p in pairs.values() if len(p) == 2]
    compared = [
        p for p in both if p["standard"].return_mean is not None and p["averaging"].return_mean is not None
    ]
    better = sum(p["averaging"].return_mean >= p["standard"].return_mean for p in compared)
    rescued = [
        p for p in both if p["standard"].return_mean is None and p["averaging"].return_mean is not None
    ]
    averaging = [s for s in summaries if s.cell.rule == "averaging" and s.return_mean is not None]
    lines.append(
        f"- Return, cell by cell: averaging >= standard in {better}/{len(compared)} cells where both have "
        f"finite runs; averaging beats zero torque in {sum(s.return_mean > zero_torque for s in averaging)}/"
        f"{len(averaging)} cells; it stays finite in the {len(rescued)} cells where every standard run "
        f"diverged (best return there "
        f"{_number(max((p['averaging'].return_mean for p in rescued), default=None), '.0f')})."
    )
    for rule in RULES:
        rows = [s for s in summaries if s.cell.rule == rule and s.return_mean is not None]
        if rows:
            best = max(rows, key=lambda s: s.return_mean)
            c = best.cell
            good = sum(s.return_mean > -400 for s in rows)
            lines.append(
                f"- Best {rule} cell: {best.return_mean:.0f} ({c.optimizer} {c.lr:g}, target {c.target}, "
                f"init {c.init_scale:g}, gamma {c.gamma:g}); {good}/{len(rows)} cells with finite runs "
                f"above -400."
            )
    lines.append(
        f"- Reference: zero torque scores {zero_torque:.0f} from the same starts; about -150 is good."
    )
    return lines


def heatmaps(summaries: list[CellSummary], out: Path) -> list[Path]:
    """divergence.png and return.png: one row per target kind, standard | averaging side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cells = [s.cell for s in summaries]
    row_keys = list(dict.fromkeys((c.optimizer, c.lr) for c in cells))
    col_keys = list(dict.fromkeys((c.init_scale, c.gamma) for c in sorted(cells, key=lambda c: c.init_scale)))
    targets = list(dict.fromkeys(c.target for c in cells))
    rules = list(dict.fromkeys(c.rule for c in cells))
    index = {
        (c.rule, c.target, (c.optimizer, c.lr), (c.init_scale, c.gamma)): s for c, s in zip(cells, summaries)
    }
    paths = []
    for name, value, cmap, limits, label in (
        ("divergence", lambda s: s.diverged_fraction, "Reds", (0.0, 1.0), "fraction of runs diverged"),
        (
            "return",
            lambda s: math.nan if s.return_mean is None else s.return_mean,
            "viridis",
            (-1600.0, -100.0),
            "mean return of the finite runs",
        ),
    ):
        fig, axes = plt.subplots(
            len(targets),
            len(rules),
            figsize=(0.75 * len(col_keys) * len(rules) + 2, 0.5 * len(row_keys) * len(targets) + 1.5),
            squeeze=False,
            constrained_layout=True,
        )
        for (t, target), (r, rule) in itertools.product(enumerate(targets), enumerate(rules)):
            ax = axes[t][r]
            data = np.full((len(row_keys), len(col_keys)), np.nan)
            for i, row in enumerate(row_keys):
                for j, col in enumerate(col_keys):
                    summary = index.get((rule, target, row, col))
                    if summary is not None:
                        data[i, j] = value(summary)
            colors = plt.get_cmap(cmap).with_extremes(bad="lightgray")
            image = ax.imshow(data, cmap=colors, vmin=limits[0], vmax=limits[1], aspect="auto")
            for i, j in itertools.product(range(len(row_keys)), range(len(col_keys))):
                text = (
                    "div"
                    if np.isnan(data[i, j])
                    else (f"{data[i, j]:.2g}" if name == "divergence" else f"{data[i, j]:.0f}")
                )
                red, green, blue, _ = image.cmap(image.norm(data[i, j]))
                dark = 0.299 * red + 0.587 * green + 0.114 * blue < 0.5 and not np.isnan(data[i, j])
                ax.text(j, i, text, ha="center", va="center", fontsize=6, color="white" if dark else "black")
            ax.set_xticks(range(len(col_keys)), [f"s={s:g}\ng={g:g}" for s, g in col_keys], fontsize=6)
            ax.set_yticks(range(len(row_keys)), [f"{o} {lr:g}" for o, lr in row_keys], fontsize=7)
            ax.set_title(f"{rule}, target {target}", fontsize=9)
        fig.colorbar(image, ax=axes, label=label, shrink=0.6)
        fig.suptitle(f"Stability map on the pendulum: {label} (s = init scale, g = gamma)")
        path = out / f"{name}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        paths.append(path)
    return paths


def report(cells, runs, seconds, updates, seeds, trunk, wall_seconds, zero_torque) -> str:
    summaries = summarize(cells, runs)
    header = [
        "# Stability map: standard vs averaging Q-networks on the torch pendulum",
        "",
        f"{len(cells)} cells x {len(seeds)} seeds ({len(runs)} networks), {updates} updates of batch "
        f"{BATCH_SIZE} from a uniform replay over the state box; averaging trunk mode `{trunk}`; "
        f"soft tau {SOFT_TAU}, hard copy every {HARD_PERIOD} updates. Diverged: a non-finite parameter or "
        f"loss, or max|theta| > {DIVERGENCE_FACTOR:g} r_max / (1 - gamma), r_max = {R_MAX:.4f}. "
        f"B = max(max|theta_0|, r_max / (1 - gamma)), the averaging bound for SGD with lr <= 1; peak = the "
        f"largest max|theta| over all updates of the finite runs. Return: greedy policy, {EVAL_STARTS} "
        f"fixed starts, {EVAL_STEPS} steps, mean over the finite runs (count in brackets).",
        "",
        f"Wall time {wall_seconds:.0f} s on one thread ("
        + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items())
        + ").",
        "",
        "## Findings",
        "",
        *findings(summaries, zero_torque),
        "",
        "## Per rule, optimizer and learning rate",
        "",
        summary_table(summaries),
        "",
        "## Every cell",
        "",
        cell_table(summaries),
        "",
    ]
    return "\n".join(header)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="96 cells x 2 seeds, 1,000 updates")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (default 0 1 2)")
    parser.add_argument("--updates", type=int, default=None, help="updates per network (default 3000)")
    parser.add_argument(
        "--out", type=Path, default=None, help="output folder (default results/stability_map)"
    )
    parser.add_argument("--trunk", choices=TRUNK_MODES, default="standard", help="averaging trunk mode")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    grid = QUICK_GRID if args.quick else FULL_GRID
    seeds = tuple(args.seeds or (QUICK_SEEDS if args.quick else SEEDS))
    updates = args.updates or (QUICK_UPDATES if args.quick else UPDATES)
    out = args.out or Path("results/stability_map/quick" if args.quick else "results/stability_map")
    out.mkdir(parents=True, exist_ok=True)
    cells = grid_cells(grid)
    start = time.perf_counter()
    runs, seconds = run_grid(cells, seeds, updates, args.trunk)
    wall = time.perf_counter() - start
    zero_torque = zero_torque_return(evaluation_starts())
    text = report(cells, runs, seconds, updates, seeds, args.trunk, wall, zero_torque)
    (out / "stability_map.md").write_text(text)
    (out / "runs.json").write_text(json.dumps(runs, indent=1))
    paths = heatmaps(summarize(cells, runs), out)
    print(text)
    print("wrote", out / "stability_map.md", out / "runs.json", *paths)


if __name__ == "__main__":
    main()
