"""The online Gaussian-exploration actor-critic of deck 000 (slides 47-52), ``algo=actor_critic``.

Every collector batch (``frames_per_batch`` steps over ``env.num_envs`` copies) is learned from
once, as the deck's loop does: Delta_k from the critic, one critic step and one actor step
(CACLA+Var: ceil(Delta_k / sqrt(var_k)) actor steps) with their own learning rates, all copies in
one tensor op. ``env.num_envs=1 algo.frames_per_batch=1`` with ``algo.optimizer=sgd`` is the
lecture's algorithm exactly. ``algo.actor_gradient=model`` with a ``model=`` (``model.dyna_ratio=0``)
moves the actor along the value gradient through the model instead of the actor rule (SVG(1),
:mod:`rltorch.objectives.model_gradient`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from rltorch.algorithms.base import Algorithm
from rltorch.algorithms.networks import build_actor, build_state_value
from rltorch.algorithms.optim import make_optimizer, optimizer_step
from rltorch.choices import ACTOR_RULES, ESTIMATORS, OPTIMIZERS, UPDATES
from rltorch.errors import ConfigError, check_choice, check_positive
from rltorch.exploration import EpsilonSchedule, GaussianExploration
from rltorch.objectives.actor_critic import ActorCriticLoss


def build_gaussian_exploration(cfg_exploration, info) -> GaussianExploration:
    schedule = EpsilonSchedule(
        cfg_exploration.schedule,
        float(cfg_exploration.start),
        float(cfg_exploration.end),
        int(cfg_exploration.steps),
        name="algo.exploration",
    )
    return GaussianExploration(
        info.action_low,
        info.action_high,
        schedule,
        random_prob=float(cfg_exploration.get("random_prob", 0.0)),
    )


class GaussianActorCritic(Algorithm):
    """What the online Gaussian-exploration actor-critics share (``algo=actor_critic``, ``algo=nac``):
    the actor h(x; vartheta) (``actor`` group), the critic V(x; theta) (``approximator`` group) with its
    TD error from :class:`ActorCriticLoss` and its optimizer, Gaussian exploration, the surfaces."""

    discrete_actions = False
    uses_actor = True
    surface_labels = ("critic V(x)", "actor h(x)")

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        check_choice(algo["update"], "algo.update", UPDATES)  # DictConfig.update is a method
        check_choice(algo.estimator, "algo.estimator", ESTIMATORS)
        check_choice(algo.optimizer, "algo.optimizer", OPTIMIZERS)
        self.actor = build_actor(
            cfg.actor, self.network_info, squash=algo.actor_squash, odd=bool(algo.actor_odd)
        )
        self.critic = build_state_value(cfg.approximator, self.network_info)
        self.exploration = build_gaussian_exploration(algo.exploration, info)
        self.acting_policy = self.policy(self.actor, self.exploration)
        self.eval_policy = self.policy(self.actor)
        self.loss = ActorCriticLoss(
            self.actor,
            self.critic,
            gamma=algo.gamma,
            critic_update=algo["update"],
            estimator=algo.estimator,
            lmbda=algo.lmbda,
            **self.actor_rule_options(algo),
        )
        self.actor_parameters = list(self.actor.parameters())
        self.critic_parameters = list(self.critic.parameters())
        critic_optimizer = algo.get("critic_optimizer") or algo.optimizer
        self.critic_optimizer = make_optimizer(
            critic_optimizer,
            self.critic_parameters,
            check_positive(algo.critic_lr, "algo.critic_lr"),
            "algo.critic_optimizer" if algo.get("critic_optimizer") else "algo.optimizer",
            kernels=self.optimizer_kernels,
        )
        self.flatten = algo.estimator == "td0"

    def actor_rule_options(self, algo) -> dict:
        """The keyword arguments of :class:`ActorCriticLoss` that shape its actor step."""
        return {}

    def transitions(self, batch: TensorDictBase) -> TensorDictBase:
        data = super().transitions(batch)
        return data.reshape(-1) if self.flatten else data

    def progress(self) -> dict[str, str]:
        return {"sigma": f"{self.exploration.sigma:.2f}"}

    def scalars(self) -> dict[str, float]:
        return {"charts/sigma": self.exploration.sigma, **super().scalars()}

    def networks(self) -> dict:
        return {"actor": self.actor, "critic": self.critic}

    def value_and_action(self, observation):
        observation = self.network_observation(observation)
        return self.loss.value(observation), self.actor.module(observation)

    def model_gradient_value(self):
        return self.critic.module


class ActorCritic(GaussianActorCritic):
    """Actor h(x; vartheta) (``actor`` group), critic V(x; theta) (``approximator`` group)."""

    mixed_precision = True

    def __init__(self, cfg, info):
        check_choice(cfg.algo.actor_rule, "algo.actor_rule", ACTOR_RULES)
        if cfg.algo.get("actor_gradient") == "model" and cfg.algo.actor_rule == "cacla_var":
            raise ConfigError(
                "algo.actor_gradient=model replaces the actor rule, and algo.actor_rule=cacla_var repeats "
                "that rule's steps: use algo.actor_rule=cacla (or deck) with the model gradient"
            )
        super().__init__(cfg, info)
        self.actor_optimizer = make_optimizer(
            cfg.algo.optimizer,
            self.actor_parameters,
            check_positive(cfg.algo.actor_lr, "algo.actor_lr"),
            kernels=self.optimizer_kernels,
        )

    def actor_rule_options(self, algo) -> dict:
        return {
            "actor_rule": algo.actor_rule,
            "var_beta": algo.var_beta,
            "var_init": algo.var_init,
            "max_repeats": algo.max_repeats,
        }

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        """One actor and one critic step on the batch, both from the critic as the batch found it (the
        actor first: under the model gradient its loss reads V(f(x, h(x))); the rule's does not)."""
        out = self.loss(data)
        actor_norm = optimizer_step(
            self.actor_optimizer, out["loss_actor"], self.actor_parameters, self.grad_clip
        )
        critic_norm = optimizer_step(
            self.critic_optimizer, out["loss_critic"], self.critic_parameters, self.grad_clip
        )
        stats = {key: value.detach() for key, value in out.items()}
        if self.loss.actor_rule == "cacla_var":
            delta = data.get("advantage").squeeze(-1)
            repeats = self.loss.repeats(delta)
            observation, action = data.get(self.actor.in_keys[0]), data.get("action")
            for step in range(1, int(repeats.max()) if repeats.numel() else 0):
                weight = (repeats > step).to(delta.dtype)
                loss = self.loss.actor_loss(observation, action, weight)
                optimizer_step(self.actor_optimizer, loss, self.actor_parameters, self.grad_clip)
            stats["actor_repeats_mean"] = repeats.float().mean()
            stats["cacla_var"] = self.loss.var.detach().clone()
        stats["grad_norm_critic"] = critic_norm
        stats["grad_norm_actor"] = actor_norm
        return stats

    def optimizers(self) -> dict:
        return {"actor": self.actor_optimizer, "critic": self.critic_optimizer}
