"""Soft actor-critic, ``algo=sac`` (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications").

The actor is a tanh-squashed Gaussian on any approximator's features (the ``actor`` group):

    [mu(x), log sigma(x)] = phi(x)^T vartheta,  z ~ N(mu(x), sigma(x)^2),  u = mid + half tanh(z)

with log pi(a|x) = sum_i [log N(z_i; mu_i, sigma_i) - log(1 - tanh(z_i)^2)] the density of the
action scaled to the unit box, a = (u - mid) / half = tanh(z) (as in Stable-Baselines3, so the
default target entropy -dim(u) means the same for every action range). The critics are
``algo.num_critics`` Q-functions on [x, u] (the ``approximator`` group, twin by default) with
Polyak-averaged targets; the temperature alpha = exp(log alpha) is tuned toward the target entropy.
Losses on replayed minibatches (:class:`SoftActorCriticLoss`):

    y = r + gamma (1 - terminated) [min_k Q^-_k(x', u') - alpha log pi(u'|x')],  u' ~ pi(.|x')
    L_critic = sum_k mean (Q_k(x, u) - y)^2
    L_actor = mean [alpha log pi(u~|x) - min_k Q_k(x, u~)],  u~ = mid + half tanh(mu + sigma eps)
    L_alpha = -mean log alpha [log pi(u~|x) + target_entropy]

They equal TorchRL's ``SACLoss`` (``tests/test_sac.py``) on direct network calls; see
:class:`SoftActorCriticLoss` for the measured cost of both. One update steps the critics, then
the actor against the updated critics together with log alpha (one Adam optimizer, a parameter
group each), then the targets; every loss reads alpha as it was before the update. That is
Stable-Baselines3's update: it steps alpha first, but its losses read the same earlier alpha.
Acting samples u ~ pi(.|x) under TorchRL's ``ExplorationType.RANDOM`` (the collectors); the
evaluation policy is the mean action mid + half tanh(mu(x)). With a goal-conditioned env and
``her.enabled`` the replay buffer is TorchRL's ``HERReplayBuffer``. ``algo.actor_gradient=model``
with a ``model=`` replaces min_k Q_k(x, u~) in L_actor by the model's lookahead
r_f(x, u~) + gamma V_soft(x'_f) (SVG(1), :mod:`rltorch.objectives.model_gradient`).
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from rltorch.algorithms.base import Algorithm
from rltorch.algorithms.networks import TensorModule, build_features, build_state_action_value, head_init
from rltorch.algorithms.optim import make_optimizer, optimizer_step
from rltorch.algorithms.replay import build_replay_buffer
from rltorch.approximators.heads import LinearHead
from rltorch.compat import foreach_lerp_
from rltorch.errors import ConfigError
from rltorch.objectives.functional import held_fixed

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


def log_one_minus_tanh_squared(z: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(z)^2) = 2 (log 2 - z - softplus(-2 z)), finite where tanh(z) rounds to +-1."""
    return 2.0 * (math.log(2.0) - z - F.softplus(-2.0 * z))


class SquashedGaussianActor(nn.Module):
    """pi(u|x): u = mid + half tanh(z), z ~ N(mu(x), sigma(x)^2), [mu, log sigma] = phi(x)^T vartheta.

    ``forward`` samples under ``ExplorationType.RANDOM`` (or none set) and returns the mean
    action mid + half tanh(mu) otherwise; :meth:`rsample` draws u~ reparameterised with its
    log pi of the unit-box action (module docstring).
    """

    def __init__(self, head: LinearHead, action_low, action_high, log_std_min: float, log_std_max: float):
        super().__init__()
        low = torch.as_tensor(action_low, dtype=torch.float32).reshape(-1)
        high = torch.as_tensor(action_high, dtype=torch.float32).reshape(-1)
        if low.shape != high.shape or not (high > low).all():
            raise ConfigError(f"action bounds need low < high, got low={low.tolist()} high={high.tolist()}")
        if head.out_dim != 2 * low.numel():
            raise ConfigError(
                f"the actor head needs 2 x {low.numel()} outputs (mu, log sigma), has {head.out_dim}"
            )
        self.head = head
        self.action_dim = low.numel()
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        self.register_buffer("action_mid", (high + low) / 2)
        self.register_buffer("action_half", (high - low) / 2)

    def moments(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """mu(x) and log sigma(x) (clamped to [log_std_min, log_std_max]), each [.., d]."""
        mu, log_std = self.head(x).split(self.action_dim, -1)
        return mu, log_std.clamp(self.log_std_min, self.log_std_max)

    def squash(self, z: torch.Tensor) -> torch.Tensor:
        return self.action_mid + self.action_half * torch.tanh(z)

    def rsample(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """u~ = mid + half tanh(mu + sigma eps), eps ~ N(0, I), and log pi(a~|x) [.., 1] (a~ = tanh(z))."""
        mu, log_std = self.moments(x)
        eps = torch.randn_like(mu)
        z = mu + log_std.exp() * eps
        log_prob = -0.5 * eps.square() - log_std - LOG_SQRT_2PI - log_one_minus_tanh_squared(z)
        return self.squash(z), log_prob.sum(-1, keepdim=True)

    def mean_action(self, x: torch.Tensor) -> torch.Tensor:
        return self.squash(self.moments(x)[0])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if exploration_type() in (ExplorationType.RANDOM, None):
            return self.rsample(x)[0]
        return self.mean_action(x)


class MeanAction(nn.Module):
    """x -> mid + half tanh(mu(x)): the actor's deterministic (evaluation) policy."""

    def __init__(self, actor: SquashedGaussianActor):
        super().__init__()
        self.actor = actor

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actor.mean_action(x)


class SoftActorCriticLoss(nn.Module):
    """SAC's critic, actor and temperature losses (module docstring) on plain tensor calls.

    ``actor``: a :class:`SquashedGaussianActor`; ``critics``: (z, u) -> Q [.., 1]; ``observation_key``
    is what they read (``observation`` or ``network_input``). Target critics are frozen deep copies,
    moved by :meth:`update_targets`; log alpha is a parameter (a buffer with ``fixed_alpha``).

    TorchRL's ``SACLoss`` computes the same quantities (on a [-1, 1] action; its ``TanhNormal``
    scores u itself elsewhere, log pi(a|x) - sum log half) through functional parameter swaps and
    a vmap over the critics' stacked parameters on every call. These direct calls cost 5.7-6.1 ms
    per update (2.5-2.7 ms of it the losses) against 11.0-13.2 ms (7.3-8.4 ms) for ``SACLoss`` and
    its optimizers on the same networks: 2 x 64 MLP actor and twin critics, batch 256,
    Pendulum-v1, one thread, three runs.
    """

    def __init__(
        self,
        actor: SquashedGaussianActor,
        critics: list[nn.Module],
        *,
        gamma: float,
        target_entropy: float,
        init_alpha: float = 1.0,
        fixed_alpha: bool = False,
        observation_key: str = "observation",
    ):
        super().__init__()
        self.actor = actor
        self.critics = nn.ModuleList(critics)
        self.target_critics = copy.deepcopy(self.critics).requires_grad_(False)
        self.gamma = float(gamma)
        self.observation_key = observation_key
        self.fixed_alpha = bool(fixed_alpha)
        log_alpha = torch.tensor(math.log(float(init_alpha)))
        if self.fixed_alpha:
            self.register_buffer("log_alpha", log_alpha)
        else:
            self.log_alpha = nn.Parameter(log_alpha)
        self.register_buffer("target_entropy", torch.tensor(float(target_entropy)))
        self._polyak_pairs = None
        self.lookahead = None  # a ModelActionValue under algo.actor_gradient=model

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def critic_parameters(self) -> list[nn.Parameter]:
        return list(self.critics.parameters())

    def actor_parameters(self) -> list[nn.Parameter]:
        return list(self.actor.parameters())

    def _min_q(self, critics: nn.ModuleList, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        q = critics[0](z, u)
        for critic in critics[1:]:
            q = torch.minimum(q, critic(z, u))
        return q

    @torch.no_grad()
    def targets(self, data: TensorDictBase, alpha: torch.Tensor) -> torch.Tensor:
        """y [B, 1] = r + gamma (1 - terminated) [min_k Q^-_k(x', u') - alpha log pi(u'|x')]."""
        next_z = data.get(("next", self.observation_key))
        next_u, next_log_prob = self.actor.rsample(next_z)
        next_value = self._min_q(self.target_critics, next_z, next_u) - alpha * next_log_prob
        reward = data.get(("next", "reward"))
        not_terminated = (~data.get(("next", "terminated"))).to(reward.dtype)
        return reward + self.gamma * not_terminated * next_value

    def loss_critic(
        self, data: TensorDictBase, alpha: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        y = self.targets(data, alpha)
        z, u = data.get(self.observation_key), data.get("action")
        predictions = [critic(z, u) for critic in self.critics]
        loss = sum((q - y).square().mean() for q in predictions)
        return loss, {"pred_value": predictions[0].detach(), "target_value": y}

    def loss_actor(
        self,
        data: TensorDictBase,
        alpha: torch.Tensor,
        sample: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """L_actor and log pi(u~|x) [B, 1] (detached); ``sample``: (u~, log pi) drawn before, else now.
        No gradient of the critics' parameters is computed (the actor step needs dQ/du only). With a
        ``lookahead`` (``algo.actor_gradient=model``) min_k Q_k(x, u~) is replaced by the model's
        Q_f(x, u~) = r_f + gamma V_soft(f(x, u~)) (:meth:`soft_value`; the actor inside it held fixed)."""
        z = data.get(self.observation_key)
        u, log_prob = self.actor.rsample(z) if sample is None else sample
        if self.lookahead is None:
            with held_fixed(self.critics):
                q = self._min_q(self.critics, z, u)
        else:
            with held_fixed(self.critics, self.actor, *self.lookahead.modules()):
                q = self.lookahead(data.get(self.lookahead.observation_key), u)
        return (alpha * log_prob - q).mean(), log_prob.detach()

    def soft_value(self, z: torch.Tensor) -> torch.Tensor:
        """V(z) = min_k Q_k(z, u') - alpha log pi(u'|z), u' ~ pi(.|z) reparameterised [.., 1]: the soft
        state value of SAC's target, on the current critics (the model lookahead's V)."""
        u, log_prob = self.actor.rsample(z)
        return self._min_q(self.critics, z, u) - self.alpha * log_prob

    def loss_alpha(self, log_prob: torch.Tensor) -> torch.Tensor:
        """-mean log alpha [log pi + target_entropy] (``log_prob`` detached)."""
        return -(self.log_alpha * (log_prob + self.target_entropy)).mean()

    def forward(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        alpha = self.alpha
        loss_critic, _ = self.loss_critic(data, alpha)
        loss_actor, log_prob = self.loss_actor(data, alpha)
        return {"loss_critic": loss_critic, "loss_actor": loss_actor, "loss_alpha": self.loss_alpha(log_prob)}

    @torch.no_grad()
    def update_targets(self, tau: float) -> None:
        """theta^- <- (1 - tau) theta^- + tau theta for every parameter of the critics."""
        if self._polyak_pairs is None:
            sources = [p.data for p in self.critics.parameters()]
            self._polyak_pairs = (sources, [p.data for p in self.target_critics.parameters()])
        foreach_lerp_(self._polyak_pairs[1], self._polyak_pairs[0], float(tau))


class SAC(Algorithm):
    """Squashed Gaussian actor (``actor`` group), ``num_critics`` Q-critics (``approximator`` group on
    [x, u]) and the entropy temperature, from a replay buffer."""

    discrete_actions = False
    mixed_precision = True
    uses_actor = True
    surface_labels = ("critic Q(x, mean u)", "mean action")

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        if float(algo.log_std_min) >= float(algo.log_std_max):
            raise ConfigError(
                f"algo.log_std_min ({algo.log_std_min}) must be < algo.log_std_max ({algo.log_std_max})"
            )
        if info.action_low is None:
            raise ConfigError(f"algo='sac' needs a continuous action space; env {info.name!r} has none")
        self.tau = float(algo.tau)
        features, in_key = build_features(cfg.actor, self.network_info)
        head = LinearHead(features, 2 * info.action_dim, **head_init(cfg.actor))
        policy = SquashedGaussianActor(
            head, info.action_low, info.action_high, algo.log_std_min, algo.log_std_max
        )
        self.actor = TensorModule(policy, in_keys=[in_key], out_keys=["action"])
        self.critics = [
            build_state_action_value(cfg.approximator, self.network_info)
            for _ in range(int(algo.num_critics))
        ]
        target_entropy = algo.target_entropy
        self.loss = SoftActorCriticLoss(
            policy,
            [critic.module for critic in self.critics],
            gamma=self.gamma,
            target_entropy=-float(info.action_dim) if target_entropy is None else float(target_entropy),
            init_alpha=float(algo.init_alpha),
            fixed_alpha=bool(algo.fixed_alpha),
            observation_key=self.network_info.observation_key,
        )
        self.acting_policy = self.policy(self.actor)
        self.eval_policy = self.policy(
            TensorModule(MeanAction(policy), in_keys=[in_key], out_keys=["action"])
        )
        self.actor_parameters = self.loss.actor_parameters()
        self.critic_parameters = self.loss.critic_parameters()
        groups = [{"params": self.actor_parameters, "lr": float(algo.actor_lr)}]
        if not self.loss.fixed_alpha:
            groups.append({"params": [self.loss.log_alpha], "lr": float(algo.alpha_lr)})
        self.actor_optimizer = make_optimizer(
            "adam", groups, float(algo.actor_lr), kernels=self.optimizer_kernels
        )
        self.critic_optimizer = make_optimizer(
            "adam", self.critic_parameters, float(algo.critic_lr), kernels=self.optimizer_kernels
        )
        self.replay_buffer = build_replay_buffer(
            algo, cfg.train.device, info, int(algo.frames_per_batch) // int(cfg.env.num_envs)
        )

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        loss = self.loss
        alpha = loss.alpha
        u, log_prob = loss.actor.rsample(data.get(loss.observation_key))
        loss_critic, meta = loss.loss_critic(data, alpha)
        stats = {
            "alpha": alpha,
            "entropy": -log_prob.detach().mean(),
            "loss_critic": loss_critic.detach(),
            "grad_norm_critic": optimizer_step(
                self.critic_optimizer, loss_critic, self.critic_parameters, self.grad_clip
            ),
            "q_mean": meta["pred_value"].mean(),
            "target_mean": meta["target_value"].mean(),
        }
        loss_actor, _ = loss.loss_actor(data, alpha, (u, log_prob))
        stats["loss_actor"] = loss_actor.detach()
        objective = loss_actor
        if not loss.fixed_alpha:
            loss_alpha = loss.loss_alpha(log_prob.detach())
            stats["loss_alpha"] = loss_alpha.detach()
            objective = loss_actor + loss_alpha
        stats["grad_norm_actor"] = optimizer_step(
            self.actor_optimizer, objective, self.actor_parameters, self.grad_clip
        )
        loss.update_targets(self.tau)
        return stats

    def model_gradient_value(self):
        return self.loss.soft_value

    def optimizers(self) -> dict:
        return {"actor": self.actor_optimizer, "critic": self.critic_optimizer}

    def scalars(self) -> dict[str, float]:
        return {"charts/alpha": float(self.loss.alpha), **super().scalars()}

    def networks(self) -> dict:
        return {"actor": self.actor, "critic": self.loss.critics}

    def value_and_action(self, observation):
        observation = self.network_observation(observation)
        action = self.loss.actor.mean_action(observation)
        return self.loss.critics[0](observation, action).squeeze(-1), action
