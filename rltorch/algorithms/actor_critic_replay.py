"""The replay (off-policy) form of the actor-critic, ``algo=actor_critic_replay``: DDPG / TD3.

The critic is a Q-function Q(x, u; theta) on [state, action] features (any approximator), learned
by TD(0) toward y = r + gamma (1 - terminated) Q^-(x', h^-(x')) from replayed minibatches; the
actor h(x; vartheta) (any approximator) moves along dQ/du: loss -Q(x, h(x)) (Silver et al. 2014),
the deterministic counterpart of slide 51's move toward actions that did better than predicted.
Exploration is the same Gaussian u = clip(h(x) + N(0, sigma^2)) as the online form (plus uniform
random actions with ``exploration.random_prob``). ``loss=td3`` adds twin critics, target
smoothing and a delayed actor (Fujimoto et al. 2018); ``update=averaging`` moves the critics' heads by
deck 001's averaging rule on normalized features (``trunk``: frozen, averaging or standard; with
``head_optimizer=sgd``, ``head_lr`` <= 1 the heads keep the averaging bound). The losses are
:class:`~rltorch.objectives.deterministic.DeterministicActorCriticLoss` (TorchRL's DDPG / TD3
quantities on plain tensor calls, tested equal to ``DDPGLoss``); with a goal-conditioned env and
``her.enabled`` the replay buffer is TorchRL's ``HERReplayBuffer``. ``algo.actor_gradient=model``
with a ``model=`` moves the actor along dQ_f/du of the model's lookahead r_f + gamma Q(x'_f, h(x'_f))
instead (SVG(1), :mod:`rltorch.objectives.model_gradient`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from rltorch.algorithms.actor_critic import build_gaussian_exploration
from rltorch.algorithms.base import Algorithm
from rltorch.algorithms.networks import build_actor, build_state_action_value
from rltorch.algorithms.optim import head_trunk_optimizer, make_optimizer, optimizer_step
from rltorch.algorithms.replay import build_replay_buffer
from rltorch.choices import REPLAY_LOSSES
from rltorch.errors import ConfigError, check_choice, check_nonnegative, check_positive
from rltorch.objectives.deterministic import DeterministicActorCriticLoss

LOSSES = REPLAY_LOSSES


class ReplayActorCritic(Algorithm):
    """Q-critic (``approximator`` group on [x, u]) and actor (``actor`` group), DDPG / TD3 losses."""

    discrete_actions = False
    mixed_precision = True
    uses_actor = True
    surface_labels = ("critic Q(x, h(x))", "actor h(x)")

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        check_choice(algo.loss, "algo.loss", LOSSES)
        self.tau = float(algo.tau)
        low, high = algo.get("target_low"), algo.get("target_high")
        if low is not None and high is not None and float(low) >= float(high):
            raise ConfigError(f"algo.target_low ({low}) must be < algo.target_high ({high})")
        self.actor = build_actor(
            cfg.actor, self.network_info, squash=algo.actor_squash, odd=bool(algo.actor_odd)
        )
        self.kind = algo.loss
        twin = self.kind == "td3"
        self.critics = [
            build_state_action_value(cfg.approximator, self.network_info) for _ in range(1 + twin)
        ]
        self.critic = self.critics[0]
        self.exploration = build_gaussian_exploration(algo.exploration, info)
        self.acting_policy = self.policy(self.actor, self.exploration)
        self.eval_policy = self.policy(self.actor)
        self.loss = DeterministicActorCriticLoss(
            self.actor.module,
            [critic.module for critic in self.critics],
            gamma=self.gamma,
            action_low=info.action_low,
            action_high=info.action_high,
            observation_key=self.network_info.observation_key,
            policy_noise=check_nonnegative(algo.policy_noise, "algo.policy_noise") if twin else 0.0,
            noise_clip=check_nonnegative(algo.noise_clip, "algo.noise_clip") if twin else 0.0,
            action_l2=check_nonnegative(algo.get("action_l2", 0.0), "algo.action_l2"),
            target_low=None if low is None else float(low),
            target_high=None if high is None else float(high),
            critic_update=algo["update"],
            trunk=algo.trunk,
            reduction=algo.reduction,
        )
        delay = algo.get("policy_delay")
        self.policy_delay = (2 if twin else 1) if delay is None else int(delay)
        self.actor_parameters = self.loss.actor_parameters()
        self.critic_parameters = self.loss.critic_parameters()
        self.actor_optimizer = make_optimizer(
            "adam",
            self.actor_parameters,
            check_positive(algo.actor_lr, "algo.actor_lr"),
            kernels=self.optimizer_kernels,
        )
        self.critic_optimizer = head_trunk_optimizer(
            self.loss.critics.named_parameters(),
            "adam",
            check_positive(algo.critic_lr, "algo.critic_lr"),
            algo.head_optimizer,
            algo.head_lr,
            kernels=self.optimizer_kernels,
        )
        self.replay_buffer = build_replay_buffer(
            algo, cfg.train.device, info, int(algo.frames_per_batch) // int(cfg.env.num_envs)
        )
        self.register_buffer("critic_updates", torch.zeros((), dtype=torch.int64))

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        loss_critic, meta = self.loss.loss_critic(data)
        stats = {
            "loss_critic": loss_critic.detach(),
            "grad_norm_critic": optimizer_step(
                self.critic_optimizer, loss_critic, self.critic_parameters, self.grad_clip
            ),
            "td_error": meta["td_error"].mean().sqrt(),
            "q_mean": meta["pred_value"].mean(),
            "target_mean": meta["target_value"].mean(),
        }
        self.critic_updates += 1
        if int(self.critic_updates) % self.policy_delay == 0:
            loss_actor = self.loss.loss_actor(data)
            stats["loss_actor"] = loss_actor.detach()
            stats["grad_norm_actor"] = optimizer_step(
                self.actor_optimizer, loss_actor, self.actor_parameters, self.grad_clip
            )
            self.loss.update_targets(self.tau)
        return stats

    def model_gradient_value(self):
        return self.loss.state_value

    def optimizers(self) -> dict:
        return {"actor": self.actor_optimizer, "critic": self.critic_optimizer}

    def progress(self) -> dict[str, str]:
        return {"sigma": f"{self.exploration.sigma:.2f}"}

    def scalars(self) -> dict[str, float]:
        return {"charts/sigma": self.exploration.sigma, **super().scalars()}

    def networks(self) -> dict:
        return {"actor": self.actor, "critic": self.loss.critics}

    def value_and_action(self, observation):
        observation = self.network_observation(observation)
        action = self.actor.module(observation)
        return self.critic.module(observation, action).squeeze(-1), action
