"""Fuzzy Q-iteration in the training app, ``algo=fuzzy_q_iteration`` (deck 000 slides 22, 38-40).

The planner of :mod:`rltorch.planning.fuzzy` behind the :class:`Algorithm` interface: its Q is
the one ``algo=approx_q approximator=fuzzy`` learns, Q(x, u_j) = sum_i phi_i(x) theta_{i,j} on
the env's state box, but theta is computed from the env's own model, one sweep of

    theta_{i,u} <- r(x_i, u) + gamma^k max_u' sum_j phi_j(f^k(x_i, u)) theta_{j,u'}

per update (:class:`~rltorch.planning.fuzzy.FuzzyBackup`), until the relative change is <=
``algo.tol`` or ``algo.max_sweeps``. An averager: it converges from any theta_0. The run directory
holds what any run's does (TensorBoard scalars per sweep, the Q and policy surfaces, greedy
evaluations on the env, checkpoints, summary.json); its step is the sweep count.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.modules import QValueModule

from rltorch.algorithms.approx_q import greedy_value_and_action
from rltorch.algorithms.base import Algorithm
from rltorch.algorithms.networks import build_q_network
from rltorch.choices import DTYPES
from rltorch.errors import ConfigError, check_choice
from rltorch.planning.fuzzy import fuzzy_backup


class FuzzyQIteration(Algorithm):
    """Sweeps of the fuzzy backup into the head theta of a fuzzy Q network; greedy in Q."""

    collects = False
    step_unit = "updates"
    step_name = "sweep"
    discrete_actions = True

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        if cfg.approximator.name != "fuzzy":
            raise ConfigError(
                f"algo=fuzzy_q_iteration plans on the cores of a fuzzy grid: use approximator=fuzzy, "
                f"not {cfg.approximator.name!r}"
            )
        if info.model is None:
            raise ConfigError(
                f"algo=fuzzy_q_iteration plans with the env's model dynamics(state, action); env "
                f"{info.name!r} has none that never terminates (use env=pendulum or env=dc_motor_pendulum)"
            )
        check_choice(algo.dtype, "algo.dtype", DTYPES)
        self.value_network = build_q_network(cfg.approximator, info)
        head = self.value_network.module
        dtype = getattr(torch, algo.dtype)
        self.backup = fuzzy_backup(
            info.model,
            head.features.base,
            info.action_values,
            self.gamma,
            substeps=int(algo.substeps),
            dtype=dtype,
        )
        self.backup.reward = self.backup.reward * self.reward_scale
        self.tol = float(algo.tol)
        self.register_buffer("theta", head.theta.detach().to(dtype).clone())
        self.register_buffer("change", torch.tensor(float("inf"), dtype=dtype))
        self.greedy_policy = self.policy(self.value_network, QValueModule(action_space="categorical"))
        self.acting_policy = self.eval_policy = self.greedy_policy

    @property
    def converged(self) -> bool:
        return bool(self.change <= self.tol)

    finished = converged

    def budget(self, cfg) -> int:
        return int(cfg.algo.max_sweeps)

    def finish_note(self, step: int, budget: int) -> str:
        if self.converged:
            return f"converged after {step} sweeps (change {float(self.change):.2e} <= algo.tol)"
        return f"stopped at algo.max_sweeps={budget} (change {float(self.change):.2e})"

    def progress(self) -> dict[str, str]:
        return {"change": f"{float(self.change):.1e}"}

    def observe(self, frames: int, env_steps: int) -> None:
        pass

    def update(self, data: TensorDictBase | None = None) -> dict[str, torch.Tensor]:
        """One sweep of the backup over every core and action."""
        with torch.no_grad():
            new = self.backup(self.theta)
            self.change.copy_(self.backup.change(self.theta, new))
            self.theta.copy_(new)
            self.value_network.module.theta.copy_(new.to(self.value_network.module.theta.dtype))
        return {"change": self.change.clone(), "q_mean": new.mean(), "theta_max_abs": new.abs().amax()}

    def optimizers(self) -> dict:
        return {}

    def networks(self) -> dict:
        return {"q": self.value_network}

    def value_and_action(self, observation):
        return greedy_value_and_action(self, self.value_network, observation)
