"""Approximate Q-learning as a TorchRL ``LossModule``: standard or averaging, one parameterization.

The value network is a :class:`~rltorch.approximators.LinearQ` (fixed features: tabular, fuzzy,
RBF, CMAC; learned features: an MLP trunk) wrapped in a ``TensorDictModule``. The loss computes

    y = r + gamma (1 - terminated) value(x')         (deck 000 slide 24; value from functional.py)

and then one of the two rules of :mod:`rltorch.objectives.functional`:

- ``update="standard"``: 1/2 (y - Q(x, a))^2, the gradient rule of deck 000 slide 41;
- ``update="averaging"``: 1/2 sum_i w_i(x) (y - theta_{i,a})^2 with normalized weights w (deck
  001; for a network, w is the softmax / normalized-relu output of the trunk).

``trunk`` says how a learned trunk is trained under the averaging update (ignored for fixed
features): ``frozen`` (w detached; only the head moves, so Q stays a convex combination of head
parameters that each move toward their targets and the head is bounded by them), ``averaging``
(the same averaging objective also moves w toward the parameters that predict y best), or
``standard`` (the head follows the averaging rule, the trunk the standard TD loss
1/2 (y - w^T theta.detach())^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

from rltorch.approximators.features import PrototypeFeatures
from rltorch.approximators.heads import LinearQ
from rltorch.choices import LOSS_FUNCTIONS, REDUCTIONS, TARGETS, TRUNK_MODES, UPDATES
from rltorch.errors import ConfigError, check_choice, check_discount
from rltorch.objectives.functional import (
    averaging_loss,
    bootstrap_value,
    standard_loss,
    td_target,
)


class ApproxQLoss(LossModule):
    """Standard or averaging approximate Q-learning / SARSA on a linear head.

    Args:
        value_network: a ``TensorDictModule`` around a :class:`LinearQ` (or a bare LinearQ
            plus ``in_key``).
        gamma: discount in [0, 1].
        update: ``standard`` or ``averaging``.
        target: ``q_learning``, ``sarsa`` (needs ``("next", "action")``) or ``expected_sarsa``.
        delay_value: keep target parameters, refreshed by TorchRL's ``HardUpdate``/``SoftUpdate``.
        double_q: choose u' with the online network, value it with the target network.
        trunk: how a learned trunk is trained under ``averaging`` (see module doc).
        loss_function: ``l2`` (the deck's rule) or ``smooth_l1`` (Huber; standard update only).
        reduction: ``mean`` or ``sum`` over the batch, or (averaging only) ``per_parameter``: each
            head entry's step is normalized by the batch weight it received (see
            ``_parameter_mass``); ``sum`` with plain SGD and learning rate
            alpha reproduces the per-sample update exactly, also for an ensemble of learners.
        head_count: c > 0 (``per_parameter`` only) scales each head entry's step by c / (c + n_{i,a}),
            n_{i,a} the weight it received in all earlier updates: a visit-count step size that
            decays like 1 / n; 0 keeps alpha constant.

    A :class:`PrototypeFeatures` trunk has its schedule (temperature, trunk freezing, load
    balancing) advanced here, once per update (``num_updates``).
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = "observation"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        priority: NestedKey = "td_error"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    value_network: TensorDictModule
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        value_network: TensorDictModule | LinearQ,
        *,
        gamma: float,
        update: str = "standard",
        target: str = "q_learning",
        delay_value: bool = True,
        double_q: bool = False,
        trunk: str = "standard",
        loss_function: str = "l2",
        reduction: str = "mean",
        in_key: NestedKey = "observation",
        head_count: float = 0.0,
    ):
        super().__init__()
        check_choice(update, "update", UPDATES)
        check_choice(target, "target", TARGETS)
        check_choice(trunk, "trunk", TRUNK_MODES)
        check_choice(loss_function, "loss_function", LOSS_FUNCTIONS)
        check_choice(reduction, "reduction", REDUCTIONS)
        if reduction == "per_parameter" and update != "averaging":
            raise ConfigError("reduction='per_parameter' applies to update='averaging' only")
        if double_q and not delay_value:
            raise ConfigError("double_q=True needs delay_value=True (a target network)")
        if not isinstance(value_network, TensorDictModule):
            value_network = TensorDictModule(value_network, in_keys=[in_key], out_keys=["action_value"])
        module = value_network.module
        if not isinstance(module, LinearQ):
            raise ConfigError(f"value_network must wrap a LinearQ, got {type(module).__name__}")
        if update == "averaging" and not module.features.normalized:
            raise ConfigError(
                f"update='averaging' needs normalized nonnegative features (phi_bar, deck 001); "
                f"{type(module.features).__name__} is not: wrap it in Normalized(...) or use an "
                f"MLP trunk with output='softmax' or 'normalized_relu'"
            )
        if loss_function == "smooth_l1" and update == "averaging":
            raise ConfigError("loss_function='smooth_l1' applies to update='standard' only")
        self.gamma = check_discount(gamma)
        self.update, self.target, self.trunk = update, target, trunk
        self.double_q, self.delay_value = double_q, delay_value
        self.loss_function, self.reduction = loss_function, reduction
        if head_count < 0 or (head_count and reduction != "per_parameter"):
            raise ConfigError(
                f"head_count must be >= 0, and 0 unless reduction='per_parameter'; got {head_count}"
            )
        self.head_count = float(head_count)
        self.set_keys(observation=value_network.in_keys[0])
        self.convert_to_functional(value_network, "value_network", create_target_params=delay_value)
        if self._prototypes() is not None:
            self.register_buffer("num_updates", torch.zeros((), dtype=torch.long))
            self.register_load_state_dict_post_hook(ApproxQLoss._advance_schedule)
        if self.head_count:
            self.register_buffer("head_mass", torch.zeros(module.num_features, module.num_actions))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        keys = self.tensor_keys
        return [
            keys.observation,
            keys.action,
            ("next", keys.reward),
            ("next", keys.terminated),
            ("next", keys.observation),
        ]

    def _q_module(self) -> LinearQ:
        return self.value_network.module

    def _next_value(self, next_obs: torch.Tensor, tensordict: TensorDictBase, epsilon) -> torch.Tensor:
        module = self._q_module()
        with torch.no_grad():
            params = self.target_value_network_params if self.delay_value else self.value_network_params
            with params.to_module(self.value_network):
                next_q = module(next_obs)
            select_q = None
            if self.double_q:
                with self.value_network_params.to_module(self.value_network):
                    select_q = module(next_obs)
            next_action = tensordict.get(("next", self.tensor_keys.action), None)
            return bootstrap_value(
                next_q, self.target, next_action=next_action, epsilon=epsilon, select_q=select_q
            )

    def _prototypes(self) -> PrototypeFeatures | None:
        return next(
            (m for m in self._q_module().features.modules() if isinstance(m, PrototypeFeatures)), None
        )

    def _advance_schedule(self, *_) -> None:
        """Sets a prototype trunk's schedule to update ``num_updates`` (also after a state load)."""
        prototypes = self._prototypes()
        if prototypes is not None:
            prototypes.set_progress(int(self.num_updates))

    @staticmethod
    def _parameter_mass(weights: torch.Tensor, action: torch.Tensor, module: LinearQ) -> torch.Tensor:
        """m_{i,a_b} = sum_b' w_i(x_b') [a_b' = a_b]: the batch weight each taken theta_{i,a} gets.

        Dividing by it makes one SGD step with rate alpha move theta_{i,a} a fraction alpha of the
        way to the w-weighted mean of its targets in the batch (deck 001's averaging backup on the
        minibatch), however rarely x activates i; theta stays a convex combination of targets.
        """
        if module.ensemble:
            raise ConfigError("reduction='per_parameter' does not support ensembles of learners")
        flat_w = weights.reshape(-1, weights.shape[-1])
        flat_a = action.reshape(-1)
        onehot = torch.nn.functional.one_hot(flat_a, module.num_actions).to(weights.dtype)
        mass = flat_w.t() @ onehot
        return mass.t()[flat_a].reshape(weights.shape).clamp_min(1e-12)

    def _count_factor(self, weights: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """c / (c + n_{i,a_b}) per sample and prototype, then n_{i,a} += this batch's weight m_{i,a}."""
        flat_a = action.reshape(-1)
        factor = (self.head_count / (self.head_count + self.head_mass)).t()[flat_a].reshape(weights.shape)
        onehot = torch.nn.functional.one_hot(flat_a, self.head_mass.shape[-1]).to(weights.dtype)
        self.head_mass += weights.reshape(-1, weights.shape[-1]).t() @ onehot
        return factor

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        obs = tensordict.get(keys.observation)
        action = tensordict.get(keys.action)
        reward = tensordict.get(("next", keys.reward))
        terminated = tensordict.get(("next", keys.terminated))
        batch = tensordict.batch_size
        action = action.reshape(batch)
        reward, terminated = reward.reshape(batch), terminated.reshape(batch)
        epsilon = (
            tensordict.get("epsilon", torch.zeros(())).reshape(-1)[:1].squeeze()
            if self.target == "expected_sarsa"
            else 0.0
        )

        self._advance_schedule()
        next_value = self._next_value(tensordict.get(("next", keys.observation)), tensordict, epsilon)
        target = td_target(reward, next_value, terminated, self.gamma)

        module = self._q_module()
        prototypes = self._prototypes()
        frozen = prototypes is not None and prototypes.trunk_frozen
        balance = None
        with self.value_network_params.to_module(self.value_network):
            with torch.set_grad_enabled(torch.is_grad_enabled() and not frozen):
                phi = module.features(obs)
            q = module.head(phi)
            q_taken = q.gather(-1, action.unsqueeze(-1)).squeeze(-1)
            if self.update == "standard":
                if self.loss_function == "smooth_l1":
                    loss = torch.nn.functional.smooth_l1_loss(q_taken, target.detach(), reduction="none")
                else:
                    loss = standard_loss(q_taken, target)
            else:
                theta_taken = module.theta_of(action, batch)
                weights = phi if self.trunk == "averaging" else phi.detach()
                if self.reduction == "per_parameter":
                    weights = weights / self._parameter_mass(phi.detach(), action, module)
                    if self.head_count:
                        weights = weights * self._count_factor(phi.detach(), action)
                loss = averaging_loss(weights, theta_taken, target)
                if (
                    prototypes is not None
                    and prototypes.load_balance
                    and self.trunk != "frozen"
                    and not frozen
                ):
                    balance = prototypes.balance_loss(phi)
                trainable = not frozen and any(p.requires_grad for p in module.features.parameters())
                if self.trunk == "standard" and trainable:
                    trunk_q = (phi * theta_taken.detach()).sum(-1)
                    trunk_loss = standard_loss(trunk_q, target)
                    loss = loss + (
                        trunk_loss / trunk_loss.numel() if self.reduction == "per_parameter" else trunk_loss
                    )

        td_error = (target - q_taken).detach()
        tensordict.set(keys.priority, td_error.abs().unsqueeze(-1), inplace=True)
        reduced = loss.mean() if self.reduction == "mean" else loss.sum()
        if balance is not None:
            reduced = reduced + balance
        if prototypes is not None:
            self.num_updates += 1
        return TensorDict(
            loss_q=reduced,
            td_error=td_error.abs().mean(),
            q_mean=q_taken.detach().mean(),
            target_mean=target.mean(),
            batch_size=[],
        )
