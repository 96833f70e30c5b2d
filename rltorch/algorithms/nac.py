"""The natural actor-critics, ``algo=nac`` (deck 000 slide 57: "natural policy gradient to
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
cover.

``natural_gradient=episodic`` is Peters & Schaal's (2008, "Natural actor-critic", Table 2) episodic
natural actor-critic instead of the incremental w: summed over an episode i of the current policy,
the compatible advantages telescope, sum_t gamma^t A^pi(x_t, u_t) = R_i - V(x_0) + gamma^H V(x_H), so
w solves the least-squares regression (:class:`EpisodicNaturalGradient`)

    R_i - b(x_0^i) = Phi_i^T w + J,   Phi_i = sum_t gamma^t psi(x_t, u_t),   R_i = sum_t gamma^t r_{t+1}

over ``episodes_per_update`` finished episodes, then vartheta += alpha_actor w once. The baseline b
is 0 (``episodic_baseline=constant``, the paper's J alone) or the TD critic's V(x_0)
(``critic``): any function of x_0 is uncorrelated with Phi_i (E[psi_t | history] = 0), so neither
biases w, and a good V(x_0) removes the return's spread over random starts.

``natural_gradient=lstd`` is their LSTD-Q(lambda) natural actor-critic (Table 1): Q(x, u) = phi(x)^T v +
psi(x, u)^T w solved by least-squares TD on the ``approximator`` group's fixed features phi and psi
(:class:`LSTDQ`), v written into V, and an actor step along w whenever w has turned by at most
``angle_tolerance`` degrees since the previous batch; the statistics are then scaled by ``lstd_forget``.
Two caveats of the online form: psi is the score of the unclipped Gaussian (actions clipped at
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
from rltorch.choices import EPISODIC_BASELINES
from rltorch.errors import (
    ConfigError,
    check_choice,
    check_integer,
    check_number,
    check_positive,
    check_probability,
)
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


def solve_linear(matrix: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """matrix^-1 rhs by LU; where the matrix is singular (a parameter psi never moves, as the centre
    core of an odd actor), the minimum-norm least-squares solution pinv(matrix) rhs. No ridge: LSTD's
    matrix has entries of order (1 - gamma), so a ridge of 1e-3 shifted V's constant by 1 %."""
    solution, info = torch.linalg.solve_ex(matrix, rhs)
    if int(info) != 0 or not bool(torch.isfinite(solution).all()):
        solution = torch.linalg.pinv(matrix) @ rhs
    return solution


class EpisodicNaturalGradient(nn.Module):
    """The episodic natural actor-critic's critic (Peters & Schaal 2008, Table 2): per env copy, the
    running sums Phi = sum_t gamma^t psi_t and R = sum_t gamma^t r_{t+1} of its current episode; at
    the episode's end, its row z = (Phi, 1) and target R - b(x_0) go into the normal equations
    G = sum_i z_i z_i^T, m = sum_i z_i (R_i - b_i) (float64, so memory is (P + 1)^2 whatever the
    episode count); :meth:`solve` returns (w, J) = (G / n)^-1 m / n (:func:`solve_linear`).

    Only episodes that start under the current policy count: :meth:`solve` (an actor step follows it)
    marks the copies' episodes in progress as stale, and they are dropped when they end (none are
    when every copy's episodes have the same length and a batch ends on their boundary)."""

    def __init__(self, num_envs: int, num_parameters: int, gamma: float):
        super().__init__()
        size = num_parameters + 1
        self.gamma = float(gamma)
        self.register_buffer("score_sum", torch.zeros(num_envs, num_parameters, dtype=torch.float64))
        self.register_buffer("return_sum", torch.zeros(num_envs, dtype=torch.float64))
        self.register_buffer("baseline", torch.zeros(num_envs, dtype=torch.float64))
        self.register_buffer("steps", torch.zeros(num_envs, dtype=torch.int64))
        self.register_buffer("current", torch.ones(num_envs, dtype=torch.bool))
        self.register_buffer("gram", torch.zeros(size, size, dtype=torch.float64))
        self.register_buffer("moment", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("episodes", torch.zeros((), dtype=torch.int64))
        self.register_buffer("begun", torch.zeros((), dtype=torch.bool))

    def begin(self, *, from_reset: bool) -> None:
        """Called before the first batch: unless the copies start from their reset there (batches
        before ``learning_starts`` went unseen), their episodes in progress are partial: dropped."""
        self.begun.fill_(True)
        self.current.fill_(bool(from_reset))

    @torch.no_grad()
    def accumulate(
        self, psi: torch.Tensor, reward: torch.Tensor, done: torch.Tensor, start_value: torch.Tensor
    ) -> None:
        """One batch of every copy's consecutive steps: psi [N, T, P], reward, done and b(x_t) [N, T]."""
        if psi.shape[0] != self.steps.shape[0]:
            raise ValueError(
                f"the episodic natural gradient tracks {self.steps.shape[0]} env copies, the batch has "
                f"{psi.shape[0]} (shape {tuple(psi.shape[:2])}: [copies, steps] expected)"
            )
        psi, reward, start_value = psi.double(), reward.double(), start_value.double()
        for t in range(psi.shape[1]):
            first = self.steps == 0
            self.baseline = torch.where(first, start_value[:, t], self.baseline)
            discount = self.gamma ** self.steps.double()
            self.score_sum += discount.unsqueeze(-1) * psi[:, t]
            self.return_sum += discount * reward[:, t]
            self.steps += 1
            ended = done[:, t]
            kept = ended & self.current
            if bool(kept.any()):
                rows = torch.cat([self.score_sum[kept], torch.ones_like(self.return_sum[kept, None])], -1)
                self.gram += rows.T @ rows
                self.moment += rows.T @ (self.return_sum[kept] - self.baseline[kept])
                self.episodes += kept.sum()
            self.score_sum[ended] = 0.0
            self.return_sum[ended] = 0.0
            self.steps[ended] = 0
            self.current |= ended

    @torch.no_grad()
    def solve(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(w [P], J): the regression over the episodes gathered since the last solve, which it clears."""
        count = max(int(self.episodes), 1)
        solution = solve_linear(self.gram / count, self.moment / count)
        self.gram.zero_()
        self.moment.zero_()
        self.episodes.zero_()
        self.current.copy_(self.steps == 0)
        return solution[:-1], solution[-1]


class NaturalStep(nn.Module):
    """What the three forms share: the TD critic's loss (an :class:`ActorCriticLoss` on the actor and V)
    and V's optimizer, the compatible features psi, and the actor step vartheta += alpha_actor w."""

    def __init__(
        self,
        loss: ActorCriticLoss,
        critic_optimizer: torch.optim.Optimizer,
        *,
        actor_lr: float,
        grad_clip: float | None = None,
    ):
        super().__init__()
        self._loss = (loss,)  # held by the algorithm: not a second copy in the state dict
        self.critic_optimizer = critic_optimizer
        self.psi = CompatibleFeatures(loss.actor_network.module)
        self.actor_lr = float(actor_lr)  # 0 freezes the actor (policy evaluation); the app asks > 0
        if not self.actor_lr >= 0:
            raise ConfigError(f"algo.actor_lr must be >= 0, got {actor_lr!r}")
        self.grad_clip = grad_clip

    @property
    def loss(self) -> ActorCriticLoss:
        return self._loss[0]

    def step_actor(self, step: torch.Tensor) -> None:
        """vartheta += alpha_actor ``step`` over the policy's trainable parameters (flattened in order)."""
        with torch.no_grad():
            offset = 0
            for parameter in self.psi.parameters():
                count = parameter.numel()
                parameter.add_(self.actor_lr * step[offset : offset + count].view_as(parameter).to(parameter))
                offset += count

    def critic_step(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        """V's TD step on the batch (writes Delta as ``advantage``); its detached diagnostics."""
        out = self.loss(data)
        stats = {key: value.detach() for key, value in out.items() if key != "loss_actor"}
        stats["grad_norm_critic"] = optimizer_step(
            self.critic_optimizer,
            out["loss_critic"],
            list(self.loss.critic_network.parameters()),
            self.grad_clip,
        )
        return stats

    def batch_scores(self, data: TensorDictBase, sigma: torch.Tensor) -> torch.Tensor:
        """psi [N, T, P] of a batch of every copy's consecutive steps [N, T]."""
        keys = self.loss.tensor_keys
        x, u = data.get(keys.observation), data.get(keys.action)
        psi = self.psi(x.reshape(-1, x.shape[-1]), u.reshape(-1, u.shape[-1]), sigma)
        return psi.reshape(*data.shape, -1)

    def begin(self, *, from_reset: bool) -> None:
        """Before every batch: whether the copies started from their reset when the first one came."""

    def optimizers(self) -> dict:
        return {"critic": self.critic_optimizer}


def _check_size(size: int, form: str, what: str) -> None:
    if size > MAX_PLAIN_PARAMETERS:
        raise ConfigError(
            f"algo.natural_gradient={form!r} keeps a {size} x {size} {what} (at most {MAX_PLAIN_PARAMETERS} "
            "entries a side): use a smaller actor or algo.natural_gradient=incremental"
        )


def _in_order(data: TensorDictBase, form: str) -> None:
    if data.batch_dims != 2:
        raise ValueError(
            f"algo.natural_gradient={form!r} reads each env copy's steps in order: a batch of shape "
            f"[copies, steps], got {tuple(data.shape)}"
        )


class NaturalActorCriticUpdate(NaturalStep):
    """The incremental form (the module docstring's rules): holds w (``compatible``) or the
    ``advantage`` module (x, u) -> A_w [B, 1] with the running Fisher estimate (``plain``), and w's
    SGD optimizer."""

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
        kernels: str = "foreach",
    ):
        super().__init__(loss, critic_optimizer, actor_lr=actor_lr, grad_clip=grad_clip)
        self.fisher_rate = check_probability(fisher_rate, "algo.fisher_rate")
        self.fisher_ridge = check_positive(fisher_ridge, "algo.fisher_ridge")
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
            "sgd", parameters, check_positive(advantage_lr, "algo.advantage_lr"), kernels=kernels
        )

    def optimizers(self) -> dict:
        return {"critic": self.critic_optimizer, "advantage": self.advantage_optimizer}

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
        stats = self.critic_step(data)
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
        self.step_actor(step)
        stats["natural_gradient_norm"] = step.norm()
        stats["vanilla_gradient_norm"] = (psi.T @ delta / psi.shape[0]).norm()
        return stats


class EpisodicNaturalActorCriticUpdate(NaturalStep):
    """The episodic form (Peters & Schaal 2008, Table 2) on batches of every copy's consecutive steps
    [N, T]: b(x_t) before V's TD step, V's step, the finished episodes into the regression
    (:class:`EpisodicNaturalGradient`), and once it holds ``episodes_per_update`` episodes one actor
    step along its w."""

    def __init__(
        self,
        loss: ActorCriticLoss,
        critic_optimizer: torch.optim.Optimizer,
        *,
        actor_lr: float,
        num_envs: int,
        episodes_per_update: int = 64,
        baseline: str = "constant",
        grad_clip: float | None = None,
    ):
        super().__init__(loss, critic_optimizer, actor_lr=actor_lr, grad_clip=grad_clip)
        size = self.psi.num_parameters
        _check_size(size + 1, "episodic", f"regression over the actor's {size} parameters")
        self.episodic = EpisodicNaturalGradient(num_envs, size, loss.gamma)
        self.episodes_per_update = check_integer(episodes_per_update, "algo.episodes_per_update", low=1)
        self.baseline = check_choice(baseline, "algo.episodic_baseline", EPISODIC_BASELINES)
        self.register_buffer("last_step_norm", torch.zeros(()))
        self.register_buffer("last_episode_value", torch.zeros(()))

    def begin(self, *, from_reset: bool) -> None:
        if not bool(self.episodic.begun):
            self.episodic.begin(from_reset=from_reset)

    def forward(self, data: TensorDictBase, sigma: torch.Tensor) -> dict[str, torch.Tensor]:
        loss = self.loss
        keys = loss.tensor_keys
        _in_order(data, "episodic")
        x = data.get(keys.observation)
        with torch.no_grad():
            if self.baseline == "critic":
                start_value = loss.value(x)
            else:
                start_value = torch.zeros(data.shape, dtype=torch.float64)
        stats = self.critic_step(data)
        self.episodic.accumulate(
            self.batch_scores(data, sigma),
            data.get(("next", keys.reward)).reshape(data.shape),
            data.get(("next", keys.done)).reshape(data.shape),
            start_value.reshape(data.shape),
        )
        stats["episodes_gathered"] = self.episodic.episodes.detach().clone().float()
        if int(self.episodic.episodes) >= self.episodes_per_update:
            step, episode_value = self.episodic.solve()
            self.step_actor(step)
            self.last_step_norm.copy_(step.norm())
            self.last_episode_value.copy_(episode_value)
        stats["natural_gradient_norm"] = self.last_step_norm.clone()
        stats["episode_value"] = self.last_episode_value.clone()
        return stats


class LSTDQ(nn.Module):
    """LSTD-Q(lambda) statistics of Peters & Schaal's (2008, Table 1) natural actor-critic: Q(x, u) =
    phi(x)^T v + psi(x, u)^T w on hat_t = (phi(x_t), psi_t) and tilde_t = (phi(x_{t+1}), 0) (zero at a
    termination), per copy a trace z (cleared at an episode's end):

        z <- lambda z + hat_t,   A <- A + z (hat_t - gamma tilde_t)^T,   b <- b + z r_{t+1},   n <- n + 1

    :meth:`solve` gives (v, w) = (A / n)^-1 b / n (:func:`solve_linear`); :meth:`forget` scales z, A, b
    and n by beta."""

    def __init__(self, num_envs: int, num_features: int, num_parameters: int, gamma: float, lmbda: float):
        super().__init__()
        size = num_features + num_parameters
        self.num_features = int(num_features)
        self.gamma, self.lmbda = float(gamma), float(lmbda)
        self.register_buffer("trace", torch.zeros(num_envs, size, dtype=torch.float64))
        self.register_buffer("a", torch.zeros(size, size, dtype=torch.float64))
        self.register_buffer("b", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def accumulate(
        self,
        phi: torch.Tensor,
        next_phi: torch.Tensor,
        psi: torch.Tensor,
        reward: torch.Tensor,
        terminated: torch.Tensor,
        done: torch.Tensor,
    ) -> None:
        """phi, next_phi [N, T, F], psi [N, T, P], reward, terminated and done [N, T]."""
        if phi.shape[0] != self.trace.shape[0]:
            raise ValueError(
                f"LSTD-Q tracks {self.trace.shape[0]} env copies, the batch has {phi.shape[0]} "
                f"(shape {tuple(phi.shape[:2])}: [copies, steps] expected)"
            )
        hat = torch.cat([phi, psi], -1).double()
        tilde = torch.cat([next_phi * ~terminated.unsqueeze(-1), torch.zeros_like(psi)], -1).double()
        difference = hat - self.gamma * tilde
        reward = reward.double()
        for t in range(hat.shape[1]):
            self.trace.mul_(self.lmbda).add_(hat[:, t])
            self.a += self.trace.T @ difference[:, t]
            self.b += self.trace.T @ reward[:, t]
            self.trace[done[:, t]] = 0.0
        self.count += hat.shape[0] * hat.shape[1]

    @torch.no_grad()
    def solve(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(v [F], w [P])."""
        count = float(self.count.clamp_min(1.0))
        solution = solve_linear(self.a / count, self.b / count)
        return solution[: self.num_features], solution[self.num_features :]

    @torch.no_grad()
    def forget(self, beta: float) -> None:
        for statistic in (self.trace, self.a, self.b, self.count):
            statistic.mul_(beta)


class LSTDNaturalActorCriticUpdate(NaturalStep):
    """The LSTD-Q(lambda) form (Peters & Schaal 2008, Table 1): after every batch [N, T], (v, w) from
    :class:`LSTDQ`, v written into V (the ``approximator`` group's linear head, on fixed features), and
    the actor stepped along w when the angle between this w and the previous batch's is at most
    ``angle_tolerance`` degrees (their step 5), after which the statistics are scaled by ``forget``."""

    def __init__(
        self,
        loss: ActorCriticLoss,
        critic_optimizer: torch.optim.Optimizer,
        *,
        actor_lr: float,
        num_envs: int,
        lmbda: float = 0.0,
        forget: float = 0.0,
        angle_tolerance: float = 5.0,
        grad_clip: float | None = None,
    ):
        super().__init__(loss, critic_optimizer, actor_lr=actor_lr, grad_clip=grad_clip)
        critic = loss.critic_network.module
        features = getattr(critic, "features", None)
        if features is None or any(p.requires_grad for p in features.parameters()):
            raise ConfigError(
                "algo.natural_gradient='lstd' solves V's weights on fixed features: it takes a linear "
                "approximator (approximator=fuzzy, rbf, cmac or one_hot), not learned features (mlp)"
            )
        size = self.psi.num_parameters
        _check_size(
            critic.num_features + size, "lstd", "LSTD-Q system over V's features and the actor's parameters"
        )
        self.angle_tolerance = check_number(angle_tolerance, "algo.angle_tolerance", low=0.0, strict=True)
        if self.angle_tolerance > 180:
            raise ConfigError(f"algo.angle_tolerance must be in (0, 180] degrees, got {angle_tolerance!r}")
        self.forget = float(forget)
        if not 0.0 <= self.forget <= 1.0:
            raise ConfigError(f"algo.lstd_forget must be in [0, 1], got {forget!r}")
        self.lstd = LSTDQ(num_envs, critic.num_features, size, loss.gamma, lmbda)
        self.register_buffer("previous", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("has_previous", torch.zeros((), dtype=torch.bool))
        self.register_buffer("actor_steps", torch.zeros((), dtype=torch.int64))

    def optimizers(self) -> dict:
        return {}

    def forward(self, data: TensorDictBase, sigma: torch.Tensor) -> dict[str, torch.Tensor]:
        loss = self.loss
        keys = loss.tensor_keys
        _in_order(data, "lstd")
        critic = loss.critic_network.module
        x, next_x = data.get(keys.observation), data.get(("next", keys.observation))
        with torch.no_grad():
            phi, next_phi = critic.features(x), critic.features(next_x)
        self.lstd.accumulate(
            phi,
            next_phi,
            self.batch_scores(data, sigma),
            data.get(("next", keys.reward)).reshape(data.shape),
            data.get(("next", keys.terminated)).reshape(data.shape),
            data.get(("next", keys.done)).reshape(data.shape),
        )
        v, w = self.lstd.solve()
        with torch.no_grad():
            critic.theta.copy_(v.view_as(critic.theta))
            out = loss(data)
        stats = {key: value.detach() for key, value in out.items() if key != "loss_actor"}
        norms = w.norm() * self.previous.norm()
        cosine = (w @ self.previous / norms).clamp(-1.0, 1.0) if float(norms) > 0 else w.new_zeros(())
        angle = torch.rad2deg(torch.arccos(cosine))
        if bool(self.has_previous) and float(angle) <= self.angle_tolerance:
            self.step_actor(w)
            self.lstd.forget(self.forget)
            self.actor_steps += 1
            self.has_previous.fill_(False)
        else:
            self.previous.copy_(w)
            self.has_previous.fill_(True)
        stats["natural_gradient_norm"] = w.norm().float()
        stats["w_angle_degrees"] = angle.float()
        stats["actor_steps"] = self.actor_steps.float()
        return stats


class NaturalActorCritic(GaussianActorCritic):
    """Actor h(x; vartheta) (``actor`` group) moved along the natural gradient w; the critic V(x; theta)
    (``approximator`` group) and w from the form of ``algo.natural_gradient``: incremental (A_w(x, u)
    compatible, or on the ``approximator`` group's features of [x, u] with ``critic_features=plain``),
    episodic or LSTD-Q(lambda)."""

    def __init__(self, cfg, info):
        super().__init__(cfg, info)
        algo = cfg.algo
        self.cfg_actor_lr = float(algo.actor_lr)
        self.env_steps = 0
        form = algo.natural_gradient
        common = {"actor_lr": algo.actor_lr, "grad_clip": self.grad_clip}
        if form == "incremental":
            advantage = None
            if algo.critic_features == "plain":
                advantage = build_state_action_value(cfg.approximator, self.network_info).module
            self.natural = NaturalActorCriticUpdate(
                self.loss,
                self.critic_optimizer,
                advantage_lr=algo.advantage_lr,
                kernels=self.optimizer_kernels,
                advantage=advantage,
                fisher_rate=algo.fisher_rate,
                fisher_ridge=algo.fisher_ridge,
                **common,
            )
            return
        if algo.critic_features != "compatible":
            raise ConfigError(
                f"algo.natural_gradient={form!r} estimates w on the compatible features psi: it takes "
                f"algo.critic_features=compatible, not {algo.critic_features!r}"
            )
        backend = cfg.collector.backend
        if backend != "local":
            raise ConfigError(
                f"algo.natural_gradient={form!r} reads each copy's steps in order from the policy it updates; "
                f"collector.backend={backend!r} collects one batch behind the learner: use collector.backend=local"
            )
        self.flatten = False
        num_envs = int(cfg.env.num_envs)
        if form == "episodic":
            self.natural = EpisodicNaturalActorCriticUpdate(
                self.loss,
                self.critic_optimizer,
                num_envs=num_envs,
                episodes_per_update=algo.episodes_per_update,
                baseline=algo.episodic_baseline,
                **common,
            )
        else:
            self.natural = LSTDNaturalActorCriticUpdate(
                self.loss,
                self.critic_optimizer,
                num_envs=num_envs,
                lmbda=algo.lstd_lambda,
                forget=algo.lstd_forget,
                angle_tolerance=algo.angle_tolerance,
                **common,
            )

    def sigma(self) -> torch.Tensor:
        """The policy's std per action dimension: the exploration's fraction of the half-range."""
        exploration = self.exploration
        return self.exploration.sigma * (exploration.high - exploration.low) / 2

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        self.natural.begin(from_reset=self.env_steps == data.numel())
        return self.natural(data, self.sigma())

    def observe(self, frames: int, env_steps: int) -> None:
        """As every learner's, and the actor's own step alpha_actor w (no optimizer) follows
        ``algo.lr_schedule`` too."""
        super().observe(frames, env_steps)
        self.env_steps = env_steps
        self.natural.actor_lr = float(self.cfg_actor_lr) * self.lr_factor

    def optimizers(self) -> dict:
        return self.natural.optimizers()

    def networks(self) -> dict:
        return {**super().networks(), "advantage": self.natural}
