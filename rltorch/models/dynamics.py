"""Models of the system for the actor-critics: a learned ensemble, or the env's exact model.

Deck 000 slide 57 ends the actor-critic with "learn a model of the system to generate new data and
improve gradient updates" (slide 58: model learning for helicopter control). A model here maps an
observation z and an action u to the next observation and the reward,

    (z', r) = f(z, u),

in the space the replay buffer stores, so that imagined transitions can stand in for real ones
(:mod:`rltorch.models.dyna`).

- :class:`EnsembleDynamics`: K multilayer perceptrons, each predicting (z' - z, r) from (z, u)
  with inputs and targets standardised by the statistics of the data it was fitted on, trained by
  mean squared error on the run's own transitions, each member on its own bootstrap resample of
  every minibatch (Chua et al. 2018); a prediction is the mean over members, or one random
  member per row (``sample=True``, the members' spread standing in for the model's uncertainty).
- :class:`LocalLinearDynamics`: local linear models z' - z = A_i z + B_i u + c_i (local quadratic
  rewards) blended by normalised RBFs over the physical state, fitted by ridge least squares over
  every transition of the run.
- :class:`ExactModel`: the env's own ``dynamics`` (its ``state`` key) read through the env's state
  maps observation -> state -> observation: what a perfect learned model would predict (tests, and
  the planners' reference).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from rltorch.approximators.normalizer import RunningNorm
from rltorch.errors import ConfigError


class EnsembleDynamics(nn.Module):
    """f_k(z, u) = (z + D_k, R_k), k = 1..K, where [D_k, R_k] = MLP_k(norm([z, u])) * scale + shift.

    The K members are one batched network (weights [K, in, out], one ``baddbmm`` per layer); the
    target statistics (of z' - z and r) are fitted by :meth:`fit_statistics` before each step.
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        ensemble: int = 5,
        hidden: Sequence[int] = (200, 200),
    ):
        super().__init__()
        if int(ensemble) < 1:
            raise ConfigError(f"model.ensemble must be >= 1, got {ensemble}")
        hidden = [int(h) for h in hidden]
        if not hidden or any(h < 1 for h in hidden):
            raise ConfigError(f"model.hidden must list positive layer sizes, got {hidden}")
        self.observation_dim, self.action_dim, self.ensemble = (
            int(observation_dim),
            int(action_dim),
            int(ensemble),
        )
        sizes = [self.observation_dim + self.action_dim, *hidden, self.observation_dim + 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = fan_in**-0.5
            self.weights.append(
                nn.Parameter(torch.empty(self.ensemble, fan_in, fan_out).uniform_(-bound, bound))
            )
            self.biases.append(nn.Parameter(torch.zeros(self.ensemble, 1, fan_out)))
        self.input_norm = RunningNorm(sizes[0], clip=10.0, eps=1e-3)
        self.target_norm = RunningNorm(sizes[-1], clip=1e6, eps=1e-3)

    @torch.no_grad()
    def fit_statistics(self, observation, action, next_observation, reward) -> None:
        """Adds a batch of real transitions to the input and target statistics."""
        self.input_norm.update(torch.cat([observation, action], -1))
        self.target_norm.update(torch.cat([next_observation - observation, reward], -1))

    def members(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Standardised predictions [K, B, d + 1] of (z' - z, r) for inputs [B, d], [B, a] (or [K, B, .])."""
        x = self.input_norm(torch.cat([observation, action.to(observation.dtype)], -1))
        if x.dim() == 2:
            x = x.expand(self.ensemble, *x.shape)
        last = len(self.weights) - 1
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x = nn.functional.silu(x)
        return x

    def loss(self, observation, action, next_observation, reward) -> torch.Tensor:
        """Mean squared error of the standardised targets, each member on its own bootstrap resample."""
        rows = observation.shape[0]
        index = torch.randint(rows, (self.ensemble, rows), device=observation.device)
        target = self.target_norm(torch.cat([next_observation - observation, reward], -1))
        prediction = self.members(observation[index], action[index])
        return (prediction - target[index]).square().mean()

    def forward(self, observation: torch.Tensor, action: torch.Tensor, *, sample: bool = False):
        """(z' [B, d], r [B, 1]): the members' mean, or one random member per row (``sample``)."""
        out = self.members(observation, action) * self.target_norm.std + self.target_norm.mean
        if sample:
            pick = torch.randint(self.ensemble, (observation.shape[0],), device=observation.device)
            out = out[pick, torch.arange(observation.shape[0], device=observation.device)]
        else:
            out = out.mean(0)
        return observation + out[..., :-1], out[..., -1:]


class LocalLinearDynamics(nn.Module):
    """Local linear models of the dynamics, blended by normalised RBFs over the physical state:

        z' - z = sum_i w_i(x) (A_i z + B_i u + c_i) = W_f^T [w(x) (x) (1, z, u)],
        r      = sum_i w_i(x) q_i(z, u)            = W_r^T [w(x) (x) (1, y, y (x) y)],  y = (z, u),

    x = from_observation(z), w(x) the normalised Gaussian RBFs on a grid over the env's state box
    (:class:`~rltorch.approximators.features.RBFGrid`, deck 000 slide 38; a Takagi-Sugeno fuzzy model,
    Takagi & Sugeno 1985). The reward's local models q_i are quadratic (the upper triangle of y y^T):
    a reward linear in u has no maximum over u, and the model-based actor gradient follows dr/du. Both
    are linear in their features phi and fitted by ridge least squares over every transition seen,

        W = (Phi^T Phi + ridge I)^-1 Phi^T Y,

    from running sums Phi^T Phi and Phi^T Y in float64 (:meth:`add`, each real transition once),
    re-solved once ``refit_every`` transitions were added since the last solve (a Cholesky solve of
    N (1 + m + m (m + 1) / 2) unknowns, 735 for 7 x 7 centres on the pendulum: about 10 ms on one thread). A linear plant (the LQR) is inside the model class: A_i = A,
    B_i = B for every i (``tests/test_dyna.py``).

    ``periodic``: entries of z that are periodic on [low, high) (the DC motor's wrapped angle), for
    which z' - z is taken modulo the period into [-P / 2, P / 2) and z + Delta wrapped back into [low,
    high): a step across the wrap is a small change, not a jump of 2 pi that the least squares would
    spread over every local model around it.
    """

    def __init__(
        self,
        features: nn.Module,
        observation_dim: int,
        action_dim: int,
        *,
        ridge: float = 1e-3,
        refit_every: int = 1,
        periodic: Sequence[int] = (),
        low: torch.Tensor | None = None,
        high: torch.Tensor | None = None,
    ):
        super().__init__()
        self.features = features
        self.periodic = tuple(int(i) for i in periodic)
        if self.periodic:
            if low is None or high is None:
                raise ValueError("periodic entries need the box low / high they wrap in")
            index = torch.tensor(self.periodic)
            self.register_buffer("periodic_index", index, persistent=False)
            self.register_buffer("periodic_low", torch.as_tensor(low).float()[index], persistent=False)
            self.register_buffer(
                "period", (torch.as_tensor(high) - torch.as_tensor(low)).float()[index], persistent=False
            )
        self.observation_dim, self.action_dim = int(observation_dim), int(action_dim)
        self.ridge, self.refit_every = float(ridge), int(refit_every)
        inputs = self.observation_dim + self.action_dim
        self.register_buffer("pairs", torch.triu_indices(inputs, inputs), persistent=False)
        size = int(features.num_features)
        dynamics_dim = size * (1 + inputs)
        reward_dim = size * (1 + inputs + self.pairs.shape[1])
        double = torch.float64
        self.register_buffer("gram_dynamics", torch.zeros(dynamics_dim, dynamics_dim, dtype=double))
        self.register_buffer("cross_dynamics", torch.zeros(dynamics_dim, self.observation_dim, dtype=double))
        self.register_buffer("gram_reward", torch.zeros(reward_dim, reward_dim, dtype=double))
        self.register_buffer("cross_reward", torch.zeros(reward_dim, 1, dtype=double))
        self.register_buffer("weight_dynamics", torch.zeros(dynamics_dim, self.observation_dim))
        self.register_buffer("weight_reward", torch.zeros(reward_dim, 1))
        self.register_buffer("count", torch.zeros((), dtype=torch.int64))
        self.register_buffer("solved", torch.zeros((), dtype=torch.int64))  # count at the last solve

    @property
    def fitted(self) -> bool:
        return int(self.solved) > 0

    def regressors(self, observation: torch.Tensor, action: torch.Tensor):
        """phi_f = w (x) (1, y) [B, N (1 + m)] and phi_r = w (x) (1, y, y (x) y) [B, N (1 + m + m (m + 1) / 2)]."""
        w = self.features(observation)
        y = torch.cat([observation, action.to(observation.dtype)], -1).to(w.dtype)
        affine = torch.cat([torch.ones_like(y[..., :1]), y], -1)
        quadratic = torch.cat([affine, y[..., self.pairs[0]] * y[..., self.pairs[1]]], -1)
        return (
            (w.unsqueeze(-1) * affine.unsqueeze(-2)).flatten(-2),
            (w.unsqueeze(-1) * quadratic.unsqueeze(-2)).flatten(-2),
        )

    def difference(self, next_observation: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """z' - z, the periodic entries modulo their period into [-P / 2, P / 2)."""
        delta = next_observation - observation
        if self.periodic:
            index, period = self.periodic_index, self.period.to(delta.dtype)
            wrapped = torch.remainder(delta[..., index] + period / 2, period) - period / 2
            delta = delta.index_copy(-1, index, wrapped)
        return delta

    def advance(self, observation: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """z + Delta, the periodic entries wrapped back into [low, low + P)."""
        next_observation = observation + delta
        if self.periodic:
            index = self.periodic_index
            low, period = self.periodic_low.to(delta.dtype), self.period.to(delta.dtype)
            wrapped = low + torch.remainder(next_observation[..., index] - low, period)
            next_observation = next_observation.index_copy(-1, index, wrapped)
        return next_observation

    @torch.no_grad()
    def add(self, observation, action, next_observation, reward) -> None:
        """Adds a batch of real transitions to the sums; re-solves once ``refit_every`` were added since
        the last solve (and at the first batch)."""
        phi_f, phi_r = (phi.double() for phi in self.regressors(observation, action))
        self.gram_dynamics += phi_f.T @ phi_f
        self.cross_dynamics += phi_f.T @ self.difference(next_observation, observation).double()
        self.gram_reward += phi_r.T @ phi_r
        self.cross_reward += phi_r.T @ reward.double()
        self.count += observation.shape[0]
        if not self.fitted or int(self.count - self.solved) >= self.refit_every:
            self.solve()

    @torch.no_grad()
    def solve(self) -> None:
        """W = (Phi^T Phi + ridge I)^-1 Phi^T Y for the dynamics and the reward (Cholesky, float64)."""
        for gram, cross, weight in (
            (self.gram_dynamics, self.cross_dynamics, self.weight_dynamics),
            (self.gram_reward, self.cross_reward, self.weight_reward),
        ):
            regularised = gram + self.ridge * torch.eye(gram.shape[0], dtype=gram.dtype, device=gram.device)
            weight.copy_(torch.cholesky_solve(cross, torch.linalg.cholesky(regularised)))
        self.solved.copy_(self.count)

    def forward(self, observation: torch.Tensor, action: torch.Tensor, *, sample: bool = False):
        """(z' [B, d], r [B, 1]); ``sample`` is accepted and ignored (one model, no members)."""
        phi_f, phi_r = self.regressors(observation, action)
        next_observation = self.advance(observation, (phi_f @ self.weight_dynamics).to(observation.dtype))
        return next_observation, (phi_r @ self.weight_reward).to(observation.dtype)


class ExactModel(nn.Module):
    """z' = to_observation(x'), (x', r) = dynamics(from_observation(z), u): the env's own model."""

    def __init__(self, dynamics, from_observation: nn.Module, to_observation):
        super().__init__()
        self.dynamics, self.from_observation, self.to_observation = dynamics, from_observation, to_observation

    def forward(self, observation: torch.Tensor, action: torch.Tensor, *, sample: bool = False):
        state, reward = self.dynamics(self.from_observation(observation), action)
        return self.to_observation(state).to(observation.dtype), reward.to(observation.dtype)


def one_step_error(model: nn.Module, observation, action, next_observation, reward) -> dict[str, float]:
    """Root mean squared one-step errors of z' (averaged over its entries) and of r."""
    with torch.no_grad():
        predicted, predicted_reward = model(observation, action)
    return {
        "observation_rmse": float((predicted - next_observation).square().mean().sqrt()),
        "reward_rmse": float((predicted_reward - reward).square().mean().sqrt()),
    }
