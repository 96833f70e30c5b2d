"""The replay actor-critic's losses on plain tensors: DDPG and TD3 in one module.

Critic (TD(0) on replayed transitions, deck 000 slide 49 with a target network):

    y = r + gamma (1 - terminated) min_k Q^-_k(x', u'),  u' = clip(h^-(x') + clip(eps, -c, c), low, high)
    L_critic = sum_k mean (Q_k(x, u) - y)^2

with one critic and eps = 0 for DDPG (Lillicrap et al. 2016), two critics and eps ~ N(0, s^2)
for TD3 (Fujimoto et al. 2018); y optionally clipped to [target_low, target_high] (the HER
baselines clip to [-1 / (1 - gamma), 0] for rewards in [-1, 0]). With ``critic_update="averaging"``
each critic Q_k(x, u) = sum_i w_i([x, u]) theta_{k,i} on normalized features w takes deck 001's
averaging objective instead,

    L_critic = sum_k mean 1/2 sum_i w_i (y - theta_{k,i})^2,

with the trunk (w's parameters) ``frozen`` (w held fixed), trained by that same ``averaging``
objective, or by the ``standard`` TD loss mean (w^T theta_k - y)^2 with theta_k held fixed (the
trunk modes of approximate Q-learning). Its gradient in theta_{k,i} is -mean w_i (y - theta_{k,i}): each head entry is pulled toward the
targets of the samples that weight it. ``reduction="per_parameter"`` divides w_i by its batch mass
m_i = sum_b w_i(x_b) and sums over the batch, so a step alpha moves theta_{k,i} a fraction alpha of the
way to the w-weighted mean of its targets (``sum`` sums, ``mean`` averages over the batch). With plain
SGD on the heads (``algo.head_optimizer=sgd``) and alpha <= 1 every step is a convex combination, and
the heads stay within max(max|theta_0|, r_max / (1 - gamma)); Adam's per-coordinate scaling does not
keep that bound. Actor
(deterministic policy gradient, Silver et al. 2014):

    L_actor = -mean Q_1(x, h(x)) + action_l2 mean ((h(x) - mid) / half)^2

or, with a model of the system (``algo.actor_gradient=model``), Q_1 replaced by the model's one-step
lookahead Q_f(x, u) = r_f(x, u) + gamma Q_1(x'_f, h(x'_f)) (SVG(1), :mod:`rltorch.objectives.model_gradient`).

TorchRL's ``DDPGLoss`` / ``TD3Loss`` compute the same quantities (``tests/test_actor_critic.py``
checks the equality with ``DDPGLoss``) through functional parameter swaps on every network call,
but have neither the target clip nor the action penalty; calling the networks directly also saves
about 1 ms per update (measured on FetchReach with HER at batch 256, one thread: 4.2 -> 3.0 ms for
2 x 64 networks, 13.7 -> 13.0 ms for 3 x 256, where the matrix products dominate). Target copies
are modules, moved by one fused Polyak lerp.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import LossModule

from rltorch.approximators.features import PrototypeFeatures
from rltorch.choices import REDUCTIONS, TRUNK_MODES, UPDATES
from rltorch.errors import ConfigError, check_choice
from rltorch.objectives.functional import averaging_loss, held_fixed


class DeterministicActorCriticLoss(LossModule):
    """DDPG (one critic) or TD3 (``num_critics=2`` with target smoothing) on tensors.

    ``actor``: z -> u (a plain module); ``critics``: (z, u) -> Q [.., 1]. ``observation_key`` is
    what they read (``observation`` or ``network_input``). Target networks are frozen deep copies,
    updated by :meth:`update_targets`.
    """

    def __init__(
        self,
        actor: nn.Module,
        critics: list[nn.Module],
        *,
        gamma: float,
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        observation_key: str = "observation",
        policy_noise: float = 0.0,
        noise_clip: float = 0.0,
        action_l2: float = 0.0,
        target_low: float | None = None,
        target_high: float | None = None,
        critic_update: str = "standard",
        trunk: str = "standard",
        reduction: str = "mean",
    ):
        super().__init__()
        check_choice(critic_update, "algo.update", UPDATES)
        self.trunk = check_choice(trunk, "algo.trunk", TRUNK_MODES)
        self.reduction = check_choice(reduction, "algo.reduction", REDUCTIONS)
        if reduction != "mean" and critic_update != "averaging":
            raise ConfigError(
                f"algo.reduction={reduction} applies to algo.update=averaging only (the standard critic "
                f"loss is the batch mean): drop it or set algo.update=averaging"
            )
        self._balanced = []  # (critic index, PrototypeFeatures) whose load balance joins the critic loss
        if critic_update == "averaging":
            for index, critic in enumerate(critics):
                features = critic.head.features
                if not features.normalized:
                    raise ConfigError(
                        f"algo.update=averaging needs normalized nonnegative critic features (phi_bar, deck "
                        f"001); {type(features).__name__} is not: use approximator=averaging_mlp, "
                        f"prototype_rbf, fuzzy or rbf (normalized)"
                    )
                for prototypes in (m for m in features.modules() if isinstance(m, PrototypeFeatures)):
                    if prototypes.trunk_updates or prototypes.temperature_end != prototypes.temperature_start:
                        raise ConfigError(
                            "approximator.trunk_updates and approximator.temperature_end are schedules of "
                            "algo=approx_q; the replay actor-critic's prototype critic keeps its trunk and "
                            "temperature: drop them"
                        )
                    if prototypes.load_balance and self.trunk != "frozen":
                        self._balanced.append((index, prototypes))
        self.critic_update = critic_update
        self.actor = actor
        self.critics = nn.ModuleList(critics)
        self.target_actor = copy.deepcopy(actor).requires_grad_(False)
        self.target_critics = copy.deepcopy(self.critics).requires_grad_(False)
        self.gamma = float(gamma)
        self.observation_key = observation_key
        self.policy_noise, self.noise_clip = float(policy_noise), float(noise_clip)
        self.action_l2 = float(action_l2)
        self.target_low, self.target_high = target_low, target_high
        low, high = torch.as_tensor(action_low).float(), torch.as_tensor(action_high).float()
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.register_buffer("action_mid", (high + low) / 2)
        self.register_buffer("action_half", (high - low) / 2)
        self._polyak_pairs = None
        self.lookahead = None  # a ModelActionValue under algo.actor_gradient=model
        key = observation_key
        self.in_keys = [key, "action", ("next", key), ("next", "reward"), ("next", "terminated")]
        self.out_keys = ["loss_critic", "loss_actor"]

    def critic_parameters(self) -> list[nn.Parameter]:
        return list(self.critics.parameters())

    def actor_parameters(self) -> list[nn.Parameter]:
        return list(self.actor.parameters())

    @torch.no_grad()
    def targets(self, data: TensorDictBase) -> torch.Tensor:
        """y [B, 1] (see the module docstring)."""
        next_z = data.get(("next", self.observation_key))
        next_u = self.target_actor(next_z)
        if self.policy_noise > 0:
            noise = torch.randn_like(next_u) * (self.policy_noise * self.action_half)
            bound = self.noise_clip * self.action_half
            next_u = torch.clamp(
                next_u + torch.maximum(torch.minimum(noise, bound), -bound), self.action_low, self.action_high
            )
        next_q = self.target_critics[0](next_z, next_u)
        for critic in self.target_critics[1:]:
            next_q = torch.minimum(next_q, critic(next_z, next_u))
        reward = data.get(("next", "reward"))
        not_terminated = (~data.get(("next", "terminated"))).to(reward.dtype)
        y = reward + self.gamma * not_terminated * next_q
        if self.target_low is not None or self.target_high is not None:
            y = y.clamp(self.target_low, self.target_high)
        return y

    def loss_critic(self, data: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        y = self.targets(data)
        z, u = data.get(self.observation_key), data.get("action")
        if self.critic_update == "averaging":
            x = torch.cat([z, u.to(z.dtype)], -1)
            with torch.set_grad_enabled(torch.is_grad_enabled() and self.trunk != "frozen"):
                weights = [critic.head.features(x) for critic in self.critics]
            heads = [critic.head.theta.squeeze(-1) for critic in self.critics]
            loss = 0.0
            for w, theta in zip(weights, heads, strict=True):
                held = w if self.trunk == "averaging" else w.detach()
                if self.reduction == "per_parameter":
                    held = held / w.detach().sum(0).clamp_min(torch.finfo(w.dtype).tiny)
                per_sample = averaging_loss(held, theta.expand(w.shape), y.squeeze(-1))
                loss = loss + (per_sample.mean() if self.reduction == "mean" else per_sample.sum())
                if self.trunk == "standard":
                    trunk_error = ((w @ theta.detach()).unsqueeze(-1) - y).square()
                    loss = loss + (trunk_error.sum() if self.reduction == "sum" else trunk_error.mean())
            for index, prototypes in self._balanced:
                loss = loss + prototypes.balance_loss(weights[index])
            predictions = [
                (w.detach() @ theta.detach()).unsqueeze(-1) for w, theta in zip(weights, heads, strict=True)
            ]
        else:
            predictions = [critic(z, u) for critic in self.critics]
            loss = sum((q - y).square().mean() for q in predictions)
        td_error = (predictions[0].detach() - y).square()
        return loss, {"td_error": td_error, "pred_value": predictions[0].detach(), "target_value": y}

    def state_value(self, z: torch.Tensor) -> torch.Tensor:
        """V(z) = Q_1(z, h(z)) [.., 1]: the critic read as a state value (the model lookahead's V)."""
        return self.critics[0](z, self.actor(z))

    def loss_actor(self, data: TensorDictBase) -> torch.Tensor:
        """The critic's parameters are held fixed (no gradient for them is computed: the actor step
        needs dQ/du only, and the critic's own step zeroes its gradients anyway). With a
        ``lookahead`` (:class:`~rltorch.objectives.model_gradient.ModelActionValue`, set by
        ``algo.actor_gradient=model``) Q_f(x, u) = r_f + gamma V(f(x, u)) replaces Q_1(x, u)."""
        z = data.get(self.observation_key)
        u = self.actor(z)
        if self.lookahead is None:
            with held_fixed(self.critics):
                q = self.critics[0](z, u)
        else:
            with held_fixed(self.critics, self.actor, *self.lookahead.modules()):
                q = self.lookahead(data.get(self.lookahead.observation_key), u)
        loss = -q.mean()
        if self.action_l2 > 0:
            loss = loss + self.action_l2 * ((u - self.action_mid) / self.action_half).square().mean()
        return loss

    def forward(self, data: TensorDictBase) -> TensorDictBase:
        from tensordict import TensorDict

        loss_critic, _ = self.loss_critic(data)
        return TensorDict({"loss_critic": loss_critic, "loss_actor": self.loss_actor(data)}, batch_size=[])

    @torch.no_grad()
    def update_targets(self, tau: float) -> None:
        """theta^- <- (1 - tau) theta^- + tau theta for every parameter and buffer of actor and critics."""
        if self._polyak_pairs is None:
            sources = [*self.actor.parameters(), *self.critics.parameters()]
            targets = [*self.target_actor.parameters(), *self.target_critics.parameters()]
            self._polyak_pairs = ([p.data for p in sources], [p.data for p in targets])
        torch._foreach_lerp_(self._polyak_pairs[1], self._polyak_pairs[0], float(tau))
