"""Deck 000's Gaussian-exploration actor-critic as a TorchRL ``LossModule`` (slides 47-52).

With the temporal difference of the critic V(x; theta) (slide 49, terminal states bootstrap 0,
truncated ones bootstrap V(x_{k+1}) as usual),

    Delta_k = r_{k+1} + gamma V(x_{k+1}; theta) - V(x_k; theta),

one SGD step with rate alpha on each loss is the deck's update:

- critic, ``critic_update="standard"``: 1/2 (y_k - V(x_k))^2 with y_k = V(x_k) + Delta_k, so
  theta <- theta + alpha_critic Delta_k dV/dtheta (slide 49); ``"averaging"``: deck 001's
  1/2 sum_i phi_bar_i(x_k) (y_k - theta_i)^2 on normalized critic features;
- actor: 1/2 w_k ||u_k - h(x_k)||^2 with u_k, w_k fixed, so
  vartheta <- vartheta + alpha_actor w_k [u_k - h(x_k)] dh/dvartheta, where
  w_k = Delta_k (``actor_rule="deck"``, slide 51: toward u_k when Delta_k > 0, away when < 0),
  w_k = [Delta_k > 0] (``"cacla"``, Van Hasselt & Wiering 2007), or, for ``"cacla_var"``,
  [Delta_k > 0] repeated ceil(Delta_k / sqrt(var_k)) times with
  var_{k+1} = (1 - beta) var_k + beta Delta_k^2 (:meth:`repeats`).

With a ``lookahead`` (``algo.actor_gradient=model``, :mod:`rltorch.objectives.model_gradient`) the
actor rule gives way to the value gradient through a model of the system (SVG(1)):
L_actor = -mean_k Q_f(x_k, h(x_k)), Q_f(x, u) = s r_f(x, u) + gamma V(f(x, u)), the critic and the
model held fixed, so vartheta moves along dQ_f/du dh/dvartheta.

``estimator="td_lambda"`` replaces y_k by TorchRL's TD(lambda) return over the time dimension
of the batch (``vec_td_lambda_return_estimate``), Delta_k = y_k - V(x_k).
h is the actor's mean before clipping (:meth:`LinearPolicy.unclipped`), so the regression
still pulls a mean that left the action box.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule
from torchrl.objectives.value.functional import vec_td_lambda_return_estimate

from rltorch.approximators.heads import LinearPolicy, LinearV
from rltorch.choices import ACTOR_RULES, ESTIMATORS, UPDATES
from rltorch.errors import ConfigError, check_choice, check_discount, check_positive, check_probability
from rltorch.objectives.functional import averaging_loss, held_fixed, standard_loss, td_target


class ActorCriticLoss(LossModule):
    """Critic and actor losses of the online actor-critic; see the module docstring for the rules.

    Args:
        actor_network: a ``TensorDictModule`` around a :class:`LinearPolicy` (any features).
        critic_network: a ``TensorDictModule`` around a :class:`LinearV` (any features).
        gamma: discount in [0, 1].
        critic_update: ``standard`` or ``averaging``.
        actor_rule: ``deck``, ``cacla`` or ``cacla_var``.
        estimator: ``td0`` or ``td_lambda`` (time is the batch's last dimension).
        lmbda: lambda of ``td_lambda``.
        var_beta, var_init, max_repeats: CACLA+Var's beta, var_0 and the cap on the repeats.
    """

    @dataclass
    class _AcceptedKeys:
        observation: NestedKey = "observation"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        advantage: NestedKey = "advantage"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network: TensorDictModule,
        critic_network: TensorDictModule,
        *,
        gamma: float,
        critic_update: str = "standard",
        actor_rule: str = "deck",
        estimator: str = "td0",
        lmbda: float = 0.9,
        var_beta: float = 0.001,
        var_init: float = 1.0,
        max_repeats: int = 20,
    ):
        super().__init__()
        check_choice(critic_update, "critic_update", UPDATES)
        check_choice(actor_rule, "actor_rule", ACTOR_RULES)
        check_choice(estimator, "estimator", ESTIMATORS)
        if not isinstance(actor_network.module, LinearPolicy):
            raise ConfigError(
                f"actor_network must wrap a LinearPolicy, got {type(actor_network.module).__name__}"
            )
        if not isinstance(critic_network.module, LinearV):
            raise ConfigError(
                f"critic_network must wrap a LinearV, got {type(critic_network.module).__name__}"
            )
        if critic_update == "averaging" and not critic_network.module.features.normalized:
            raise ConfigError(
                f"critic_update='averaging' needs normalized nonnegative critic features (phi_bar, deck 001); "
                f"{type(critic_network.module.features).__name__} is not: use fuzzy, rbf (normalized) or "
                f"averaging_mlp"
            )
        if int(max_repeats) < 1:
            raise ConfigError(f"max_repeats must be >= 1, got {max_repeats}")
        self.gamma = check_discount(gamma)
        self.lmbda = check_probability(lmbda, "lmbda")
        self.critic_update, self.actor_rule, self.estimator = critic_update, actor_rule, estimator
        self.var_beta = check_probability(var_beta, "var_beta")
        self.max_repeats = int(max_repeats)
        self.actor_network = actor_network
        self.critic_network = critic_network
        self.register_buffer("var", torch.tensor(check_positive(var_init, "var_init")))
        self.set_keys(observation=actor_network.in_keys[0])
        self.lookahead = None  # a ModelActionValue under algo.actor_gradient=model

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
            ("next", keys.done),
            ("next", keys.observation),
        ]

    # -- pieces, usable on their own (tests, CACLA+Var's repeated steps) -------------------------
    def value(self, observation: torch.Tensor) -> torch.Tensor:
        return self.critic_network.module(observation).squeeze(-1)

    def targets(
        self, tensordict: TensorDictBase, value: torch.Tensor, next_value: torch.Tensor | None = None
    ) -> torch.Tensor:
        """y_k (TD(0) or TD(lambda)), detached; ``value`` = V(x_k) of the batch, ``next_value``
        V(x_{k+1}) (computed here when not given)."""
        keys = self.tensor_keys
        reward = tensordict.get(("next", keys.reward)).reshape(value.shape).to(value.dtype)
        terminated = tensordict.get(("next", keys.terminated)).reshape(value.shape)
        with torch.no_grad():
            if next_value is None:
                next_value = self.value(tensordict.get(("next", keys.observation)))
            next_value = next_value.detach()
            if self.estimator == "td0" or self.lmbda == 0.0:
                return td_target(reward, next_value, terminated, self.gamma)
            if value.ndim < 2:
                raise ConfigError(
                    "estimator='td_lambda' needs a time dimension: a batch of shape [envs, steps]"
                )
            done = tensordict.get(("next", keys.done)).reshape(value.shape)
            return vec_td_lambda_return_estimate(
                self.gamma,
                self.lmbda,
                next_value.unsqueeze(-1),
                reward.unsqueeze(-1),
                done.unsqueeze(-1),
                terminated.unsqueeze(-1),
            ).squeeze(-1)

    def critic_loss(
        self, observation: torch.Tensor, target: torch.Tensor, value: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Per-sample critic loss: standard 1/2 (y - V)^2 or averaging 1/2 sum_i phi_bar_i (y - theta_i)^2
        (``value``: V(x) with its graph, when already computed)."""
        module = self.critic_network.module
        if self.critic_update == "standard":
            return standard_loss(self.value(observation) if value is None else value, target)
        phi = module.features(observation).detach()
        theta = module.theta.squeeze(-1).expand(phi.shape)
        return averaging_loss(phi, theta, target)

    def actor_loss(
        self, observation: torch.Tensor, action: torch.Tensor, weight: torch.Tensor
    ) -> torch.Tensor:
        """mean_k 1/2 w_k ||u_k - h(x_k)||^2 (u_k and w_k fixed): its SGD step is slide 51's update."""
        mean = self.actor_network.module.unclipped(observation)
        if mean.shape[-1] != action.shape[-1]:
            raise ConfigError(
                f"actor outputs {mean.shape[-1]} action values but the action has {action.shape[-1]}"
            )
        squared = (action.detach().to(mean.dtype) - mean).pow(2).sum(-1)
        return (0.5 * weight.detach() * squared).mean()

    def model_actor_loss(self, observation: torch.Tensor, model_observation: torch.Tensor) -> torch.Tensor:
        """-mean_k Q_f(x_k, h(x_k)) through the ``lookahead`` (``observation``: what the actor reads,
        ``model_observation``: what the model reads); no gradient into the critic or the model."""
        flat = observation.reshape(-1, observation.shape[-1])
        action = self.actor_network.module(flat)
        with held_fixed(self.critic_network, *self.lookahead.modules()):
            q = self.lookahead(model_observation.reshape(-1, model_observation.shape[-1]), action)
        return -q.mean()

    def actor_weight(self, delta: torch.Tensor) -> torch.Tensor:
        """w_k of the first actor step: Delta_k (deck) or [Delta_k > 0] (cacla, cacla_var)."""
        if self.actor_rule == "deck":
            return delta
        return (delta > 0).to(delta.dtype)

    def repeats(self, delta: torch.Tensor) -> torch.Tensor:
        """CACLA+Var's number of steps per sample: ceil(Delta / sqrt(var)) where Delta > 0, else 0,
        capped at ``max_repeats``; then var <- (1 - beta) var + beta mean(Delta^2) (exact for one sample)."""
        count = torch.ceil(delta / self.var.sqrt()).clamp(0, self.max_repeats)
        count = torch.where(delta > 0, count, torch.zeros_like(count)).long()
        self.var.mul_(1 - self.var_beta).add_(self.var_beta * delta.detach().pow(2).mean())
        return count

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """loss_critic, loss_actor (the first actor step) and the diagnostics; writes ``advantage``."""
        keys = self.tensor_keys
        observation = tensordict.get(keys.observation)
        action = tensordict.get(keys.action)
        both = self.value(torch.cat([observation, tensordict.get(("next", keys.observation))]))
        value, next_value = both.split(observation.shape[0])
        target = self.targets(tensordict, value.detach(), next_value)
        delta = (target - value).detach()
        tensordict.set(keys.advantage, delta.unsqueeze(-1))
        loss_critic = self.critic_loss(observation, target, value).mean()
        if self.lookahead is None:
            loss_actor = self.actor_loss(observation, action, self.actor_weight(delta))
        else:
            loss_actor = self.model_actor_loss(observation, tensordict.get(self.lookahead.observation_key))
        return TensorDict(
            loss_critic=loss_critic,
            loss_actor=loss_actor,
            td_error=delta.abs().mean(),
            advantage_mean=delta.mean(),
            value_mean=value.detach().mean(),
            target_mean=target.mean(),
            positive_fraction=(delta > 0).float().mean(),
            batch_size=[],
        )
