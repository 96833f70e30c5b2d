"""The incremental natural actor-critic, ``algo=nac`` (deck 000 slide 57: "natural policy gradient to
speed up learning; compatible BFs for the critic to guarantee convergence").

The policy is the online actor-critic's Gaussian, pi(u|x) = N(h(x; vartheta), diag sigma^2) (slide 50;
``algo.exploration.start`` is sigma as a fraction of the action half-range), and its compatible
features are the score (Sutton, McAllester, Singh & Mansour 2000; Konda & Tsitsiklis 2000):

    psi(x, u) = grad_vartheta log pi(u|x) = dh/dvartheta^T (u - h(x)) / sigma^2,

one vector per sample (:class:`CompatibleFeatures`: in closed form phi(x) (u - h(x))^T / sigma^2 for a
linear actor h = phi(x)^T vartheta on fixed features, else per-sample gradients with ``torch.func``).
The advantage critic A_w(x, u) = psi(x, u)^T w is compatible: grad_w A_w = psi = grad_vartheta log pi,
so the w minimising E[(A^pi - A_w)^2] makes E[psi A_w] = F w the exact policy gradient, F = E[psi psi^T]
the Fisher matrix, and w = F^-1 grad J is the natural gradient (Kakade 2002; Peters & Schaal 2008).

Each collector batch is one step of Bhatnagar, Sutton, Ghavamzadeh & Lee (2009), "Natural actor-critic
algorithms", Algorithm 3 (discounted here, as the project's critics are; the mean over the batch):

    Delta_k = r_{k+1} + gamma V(x_{k+1}) - V(x_k)              (:class:`ActorCriticLoss`, as algo=actor_critic)
    theta   <- theta + alpha_critic Delta_k dV/dtheta           (V: the ``approximator`` group)
    w       <- w + beta (Delta_k - psi_k^T w) psi_k             (SGD on 1/2 (Delta_k - A_w)^2)
    vartheta <- vartheta + alpha_actor w                        (the actor: the ``actor`` group)

E[Delta_k | x_k, u_k] = A^pi(x_k, u_k) for the exact V, and any baseline V(x_k) drops out of
E[Delta psi] since E_u[psi] = 0, so the fixed point of w is F^-1 E[psi A^pi]. ``critic_features=plain``
replaces psi in the critic by the ``approximator`` group's features of [x, u] (not compatible), and
the actor then follows (F_k + ridge I)^-1 mean psi A_w, F_k a bias-corrected running mean of psi psi^T
(Bhatnagar et al.'s G_t): the same natural step with a critic that the compatibility theorem does not
cover. Two caveats of the online form: psi is the score of the unclipped Gaussian (actions clipped at
the bounds bias it; keep the bounds wide), and of the sigma at update time (exact for a constant sigma).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torch.func import functional_call, grad, vmap

from rltorch.algorithms.actor_critic import GaussianActorCritic
from rltorch.algorithms.networks import build_state_action_value
from rltorch.algorithms.optim import make_optimizer, optimizer_step
from rltorch.approximators.heads import LinearPolicy
from rltorch.errors import ConfigError, check_positive, check_probability
from rltorch.objectives.actor_critic import ActorCriticLoss

MAX_PLAIN_PARAMETERS = 2048  # critic_features=plain keeps a P x P Fisher estimate of the actor's P parameters


class _Mean(nn.Module):
    """x -> h(x) before clipping: the mean of the Gaussian policy."""

    def __init__(self, policy: LinearPolicy):
        super().__init__()
        self.policy = policy

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.policy.unclipped(x)


class CompatibleFeatures:
    """psi(x, u) = dh/dvartheta^T (u - h(x)) / sigma^2 [B, P] over the policy's trainable parameters
    (flattened in ``named_parameters`` order), for observations [B, d], actions [B, M], sigma [M].

    A linear actor on fixed features (``squash="clip"``, not odd) takes the closed form
    psi = phi(x) (u - h(x))^T / sigma^2 (theta [N, M] flattened row-major); any other actor (MLP
    features, tanh squash, odd) the per-sample gradient of (u - h(x))^T / sigma^2 h(x; vartheta)
    (``torch.func.vmap`` of ``grad``, the factor held fixed).
    """

    def __init__(self, policy: LinearPolicy):
        self.policy = policy
        self.mean = _Mean(policy)
        self.names = [name for name, p in policy.named_parameters() if p.requires_grad]
        self.num_parameters = sum(p.numel() for p in self.parameters())
        self.closed_form = self.names == ["theta"] and policy.squash == "clip" and not policy.odd

    def parameters(self) -> list[nn.Parameter]:
        named = dict(self.policy.named_parameters())
        return [named[name] for name in self.names]

    def __call__(self, x: torch.Tensor, u: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            mean = self.policy.unclipped(x)
            factor = (u.to(mean.dtype) - mean) / sigma.to(mean).square()
            if self.closed_form:
                return (self.policy.features(x).unsqueeze(-1) * factor.unsqueeze(-2)).flatten(-2)
        return self.per_sample(x, factor)

    def per_sample(self, x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
        """grad_vartheta factor_b^T h(x_b; vartheta) for every sample b: [B, P]."""
        params = {f"policy.{name}": p.detach() for name, p in zip(self.names, self.parameters(), strict=True)}
        frozen = {f"policy.{name}": b for name, b in self.policy.named_buffers()}
        frozen |= {
            f"policy.{name}": p.detach()
            for name, p in self.policy.named_parameters()
            if name not in self.names
        }

        def score(trainable, x1, c1):
            h = functional_call(self.mean, {**trainable, **frozen}, (x1.unsqueeze(0),)).squeeze(0)
            return (h * c1).sum()

        grads = vmap(grad(score), in_dims=(None, 0, 0))(params, x, factor)
        return torch.cat([grads[f"policy.{name}"].reshape(x.shape[0], -1) for name in self.names], -1)


class NaturalActorCriticUpdate(nn.Module):
    """One step of the module docstring's rules, given the TD critic's loss (an :class:`ActorCriticLoss`
    on the actor and V) and V's optimizer. Holds w (``compatible``) or the ``advantage`` module
    (x, u) -> A_w [B, 1] with the running Fisher estimate (``plain``), and w's SGD optimizer."""

    def __init__(
        self,
        loss: ActorCriticLoss,
        critic_optimizer: torch.optim.Optimizer,
        *,
        actor_lr: float,
        advantage_lr: float,
        advantage: nn.Module | None = None,
        fisher_rate: float = 0.01,
        fisher_ridge: float = 1e-3,
        grad_clip: float | None = None,
    ):
        super().__init__()
        self._loss = (loss,)  # held by the algorithm: not a second copy in the state dict
        self.critic_optimizer = critic_optimizer
        self.psi = CompatibleFeatures(loss.actor_network.module)
        self.actor_lr = float(actor_lr)  # 0 freezes the actor (policy evaluation); the app asks > 0
        if not self.actor_lr >= 0:
            raise ConfigError(f"algo.actor_lr must be >= 0, got {actor_lr!r}")
        self.fisher_rate = check_probability(fisher_rate, "algo.fisher_rate")
        self.fisher_ridge = check_positive(fisher_ridge, "algo.fisher_ridge")
        self.grad_clip = grad_clip
        size = self.psi.num_parameters
        self.compatible = advantage is None
        if self.compatible:
            self.w = nn.Parameter(torch.zeros(size))
            parameters = [self.w]
        else:
            if size > MAX_PLAIN_PARAMETERS:
                raise ConfigError(
                    f"algo.critic_features='plain' keeps a {size} x {size} Fisher estimate of the actor's "
                    f"{size} parameters (at most {MAX_PLAIN_PARAMETERS}): use a smaller actor or "
                    f"critic_features=compatible"
                )
            self.advantage = advantage
            parameters = list(advantage.parameters())
            self.register_buffer("fisher", torch.zeros(size, size))
            self.register_buffer("fisher_steps", torch.zeros((), dtype=torch.int64))
        self.advantage_parameters = parameters
        self.advantage_optimizer = make_optimizer(
            "sgd", parameters, check_positive(advantage_lr, "algo.advantage_lr")
        )

    @property
    def loss(self) -> ActorCriticLoss:
        return self._loss[0]

    def advantage_of(self, x: torch.Tensor, u: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
        """A_w(x, u) [B]: psi^T w, or the plain critic."""
        if self.compatible:
            return psi @ self.w
        return self.advantage(x, u).reshape(-1)

    @torch.no_grad()
    def direction(self, x: torch.Tensor, u: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
        """The actor's step direction [P]: w, or (F_k + ridge I)^-1 mean psi A_w (plain)."""
        if self.compatible:
            return self.w.detach().clone()
        self.fisher_steps += 1
        self.fisher.lerp_(psi.T @ psi / psi.shape[0], self.fisher_rate)
        fisher = self.fisher / (1 - (1 - self.fisher_rate) ** int(self.fisher_steps))
        eye = torch.eye(fisher.shape[0], dtype=fisher.dtype, device=fisher.device)
        gradient = psi.T @ self.advantage_of(x, u, psi) / psi.shape[0]
        step, info = torch.linalg.solve_ex(fisher + self.fisher_ridge * eye, gradient)
        return step if int(info) == 0 else torch.full_like(gradient, float("nan"))

    def forward(self, data: TensorDictBase, sigma: torch.Tensor) -> dict[str, torch.Tensor]:
        """V, w and actor steps on a batch of transitions; ``sigma`` [M]: the policy's std. Detached stats."""
        loss = self.loss
        out = loss(data)
        stats = {key: value.detach() for key, value in out.items() if key != "loss_actor"}
        stats["grad_norm_critic"] = optimizer_step(
            self.critic_optimizer, out["loss_critic"], list(loss.critic_network.parameters()), self.grad_clip
        )
        delta = data.get("advantage").reshape(-1)
        x = data.get(loss.tensor_keys.observation)
        x = x.reshape(-1, x.shape[-1]) if x.dtype.is_floating_point else x.reshape(-1)
        u = data.get(loss.tensor_keys.action)
        u = u.reshape(-1, u.shape[-1])
        psi = self.psi(x, u, sigma)
        loss_advantage = 0.5 * (delta - self.advantage_of(x, u, psi)).square().mean()
        stats["loss_advantage"] = loss_advantage.detach()
        stats["grad_norm_advantage"] = optimizer_step(
            self.advantage_optimizer, loss_advantage, self.advantage_parameters, self.grad_clip
        )
        step = self.direction(x, u, psi)
        with torch.no_grad():
            offset = 0
            for parameter in self.psi.parameters():
                count = parameter.numel()
                parameter.add_(self.actor_lr * step[offset : offset + count].view_as(parameter))
                offset += count
        stats["natural_gradient_norm"] = step.norm()
        stats["vanilla_gradient_norm"] = (psi.T @ delta / psi.shape[0]).norm()
        return stats


class NaturalActorCritic(GaussianActorCritic):
    """Actor h(x; vartheta) (``actor`` group) moved along the natural gradient w; critics V(x; theta)
    (``approximator`` group) and A_w(x, u) (compatible, or the ``approximator`` group's features of
    [x, u] with ``critic_features=plain``)."""

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        advantage = None
        if algo.critic_features == "plain":
            advantage = build_state_action_value(cfg.approximator, self.network_info).module
        self.cfg_actor_lr = float(algo.actor_lr)
        self.natural = NaturalActorCriticUpdate(
            self.loss,
            self.critic_optimizer,
            actor_lr=algo.actor_lr,
            advantage_lr=algo.advantage_lr,
            advantage=advantage,
            fisher_rate=algo.fisher_rate,
            fisher_ridge=algo.fisher_ridge,
            grad_clip=self.grad_clip,
        )

    def sigma(self) -> torch.Tensor:
        """The policy's std per action dimension: the exploration's fraction of the half-range."""
        exploration = self.exploration
        return self.exploration.sigma * (exploration.high - exploration.low) / 2

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        return self.natural(data, self.sigma())

    def observe(self, frames: int, env_steps: int) -> None:
        """As every learner's, and the actor's own step alpha_actor w (no optimizer) follows
        ``algo.lr_schedule`` too."""
        super().observe(frames, env_steps)
        self.natural.actor_lr = float(self.cfg_actor_lr) * self.lr_factor

    def optimizers(self) -> dict:
        return {"critic": self.critic_optimizer, "advantage": self.natural.advantage_optimizer}

    def networks(self) -> dict:
        return {**super().networks(), "advantage": self.natural}
