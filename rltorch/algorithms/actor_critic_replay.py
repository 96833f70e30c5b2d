"""The replay (off-policy) form of the actor-critic, ``algo=actor_critic_replay``: DDPG / TD3.

The critic is a Q-function Q(x, u; theta) on [state, action] features (any approximator), learned
by TD(0) toward y = r + gamma (1 - terminated) Q^-(x', h^-(x')) from replayed minibatches; the
actor h(x; vartheta) (any approximator) moves along dQ/du: loss -Q(x, h(x)) (Silver et al. 2014),
the deterministic counterpart of slide 51's move toward actions that did better than predicted.
Exploration is the same Gaussian u = clip(h(x) + N(0, sigma^2)) as the online form. TorchRL's
``DDPGLoss`` or ``TD3Loss`` (twin critics, target smoothing, the actor and the targets updated
every ``policy_delay`` critic steps) compute the losses; ``ForeachSoftUpdate`` (TorchRL's ``SoftUpdate``, fused) moves the targets.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import DDPGLoss, TD3Loss

from rltorch.algorithms.actor_critic import build_gaussian_exploration
from rltorch.algorithms.base import Algorithm, optimizer_step
from rltorch.errors import ConfigError, check_choice, check_nonnegative, check_positive
from rltorch.objectives.updaters import ForeachSoftUpdate
from rltorch.training.builders import (
    build_actor,
    build_replay_buffer,
    build_state_action_value,
    make_optimizer,
)

LOSSES = ("ddpg", "td3")


class ReplayActorCritic(Algorithm):
    """Q-critic (``approximator`` group on [x, u]) and actor (``actor`` group), TorchRL DDPG / TD3 losses."""

    discrete_actions = False
    uses_actor = True
    surface_labels = ("critic Q(x, h(x))", "actor h(x)")
    state_keys = ("loss", "buffer_size", "actor_squash", "input_norm", "her.enabled")

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        check_choice(algo.loss, "algo.loss", LOSSES)
        tau = float(algo.tau)
        if not 0.0 < tau <= 1.0:
            raise ConfigError(f"algo.tau must be in (0, 1], got {algo.tau}")
        if int(algo.policy_delay) < 1:
            raise ConfigError(f"algo.policy_delay must be >= 1, got {algo.policy_delay}")
        self.actor = build_actor(cfg.actor, self.network_info, squash=algo.actor_squash)
        self.critic = build_state_action_value(cfg.approximator, self.network_info)
        self.exploration = build_gaussian_exploration(algo.exploration, info)
        self.acting_policy = self.policy(self.actor, self.exploration)
        self.eval_policy = self.policy(self.actor)
        self.kind = algo.loss
        half_range = float(((info.action_high - info.action_low) / 2).mean())
        if self.kind == "td3":
            self.loss = TD3Loss(
                self.actor,
                self.critic,
                bounds=(info.action_low, info.action_high),
                num_qvalue_nets=2,
                policy_noise=check_nonnegative(algo.policy_noise, "algo.policy_noise") * half_range,
                noise_clip=check_nonnegative(algo.noise_clip, "algo.noise_clip") * half_range,
                loss_function="l2",
            )
            self.policy_delay = int(algo.policy_delay)
            self.critic_params = self.loss.qvalue_network_params  # [2, ...]: TD3's twin critics
        else:
            self.loss = DDPGLoss(
                self.actor, self.critic, delay_actor=True, delay_value=True, loss_function="l2"
            )
            self.policy_delay = 1
            self.critic_params = self.loss.value_network_params
        critic_params = list(self.critic_params.values(True, True))
        self.loss.make_value_estimator("td0", gamma=self.gamma)
        self.target_updater = ForeachSoftUpdate(self.loss, tau=tau)
        self.actor_parameters = list(self.loss.actor_network_params.values(True, True))
        self.critic_parameters = critic_params
        self.actor_optimizer = make_optimizer(
            "adam", self.actor_parameters, check_positive(algo.actor_lr, "algo.actor_lr")
        )
        self.critic_optimizer = make_optimizer(
            "adam", self.critic_parameters, check_positive(algo.critic_lr, "algo.critic_lr")
        )
        self.replay_buffer = build_replay_buffer(
            algo, cfg.train.device, info, int(algo.frames_per_batch) // int(cfg.env.num_envs)
        )
        self.register_buffer("critic_updates", torch.zeros((), dtype=torch.int64))

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        if self.kind == "td3":
            loss_critic, meta = self.loss.value_loss(data)
        else:
            loss_critic, meta = self.loss.loss_value(data)
        stats = {
            "loss_critic": loss_critic.detach(),
            "grad_norm_critic": optimizer_step(
                self.critic_optimizer, loss_critic, self.critic_parameters, self.grad_clip
            ),
            "td_error": meta["td_error"].detach().mean().sqrt(),
            "q_mean": meta["pred_value"].detach().mean(),
            "target_mean": meta["target_value"].detach().mean(),
        }
        self.critic_updates += 1
        if int(self.critic_updates) % self.policy_delay == 0:
            loss_actor, _ = self.loss.actor_loss(data) if self.kind == "td3" else self.loss.loss_actor(data)
            stats["loss_actor"] = loss_actor.detach()
            stats["grad_norm_actor"] = optimizer_step(
                self.actor_optimizer, loss_actor, self.actor_parameters, self.grad_clip
            )
            self.target_updater.step()
        return stats

    def optimizers(self) -> dict:
        return {"actor": self.actor_optimizer, "critic": self.critic_optimizer}

    def scalars(self) -> dict[str, float]:
        return {"charts/sigma": self.exploration.sigma, **super().scalars()}

    def networks(self) -> dict:
        return {"actor": self.actor, "critic": self.critic_params}

    def value_and_action(self, observation):
        observation = self.network_observation(observation)
        action = self.actor.module(observation)
        params = self.critic_params[0] if self.kind == "td3" else self.critic_params
        with params.to_module(self.critic):
            value = self.critic.module(observation, action).squeeze(-1)
        return value, action
