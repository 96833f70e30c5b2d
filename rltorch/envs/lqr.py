"""A scalar linear-quadratic regulator, batched in torch, with the closed forms of its linear Gaussian
policies (the exact answers the natural actor-critic is tested against, issue 20 section 1).

Plant: x' = a x + b u + sigma_w w, w ~ N(0, 1); reward r = -(q x^2 + r u^2), u the clipped action.
Stateless in TorchRL's sense like the pendulums (:mod:`rltorch.envs.pendulum`): ``"state"`` [*B, 1]
and ``"step_count"`` travel in the tensordict; the observation is the state.

Closed forms (:class:`ScalarLQR`), for the policy u = -k x + sigma eps, eps ~ N(0, 1), discount gamma
and gamma (a - b k)^2 < 1. Write s^2 = b^2 sigma^2 + sigma_w^2 for the noise x' receives.

- Value: V_k(x) = -(P_k x^2 + c_k), from P x^2 + c = (q + r k^2) x^2 + r sigma^2 + gamma E[P x'^2 + c]
  with E[x'^2] = (a - b k)^2 x^2 + s^2:
  P_k = (q + r k^2) / D_k, D_k = 1 - gamma (a - b k)^2, c_k = (r sigma^2 + gamma P_k s^2) / (1 - gamma).
- Objective from starts x_0 ~ mu with E x_0^2 = m_0: J(k) = -(P_k m_0 + c_k).
- Score: log pi(u|x) = -(u + k x)^2 / (2 sigma^2) + const, psi_k = d log pi / dk = -eps x / sigma.
- Policy gradient: dJ/dk = -(m_0 + gamma s^2 / (1 - gamma)) dP_k/dk, and from P_k = N / D,
  -D_k dP_k/dk = 2 [gamma P_k a b - k (r + gamma P_k b^2)] =: 2 G_k, so dJ/dk = 2 S_k G_k with
  S_k = (m_0 + gamma s^2 / (1 - gamma)) / D_k = sum_t gamma^t E[x_t^2] (the discounted second moment
  of the visited states: E x_{t+1}^2 = (a - b k)^2 E x_t^2 + s^2). This is the policy-gradient theorem
  (Sutton et al. 2000), sum_t gamma^t E[psi_t Q(x_t, u_t)], term by term: by Stein's lemma
  E_eps[psi Q] = -x E_u[dQ/du] = 2 x^2 G_k.
- Fisher matrix of the same weighting: F_k = sum_t gamma^t E[psi_t^2] = S_k / sigma^2.
- Natural gradient: F_k^-1 dJ/dk = 2 sigma^2 G_k, which does not depend on the start distribution:
  any state weighting d gives E_d[psi A] / E_d[psi^2] = 2 E_d[x^2] G_k / (E_d[x^2] / sigma^2). So the
  compatible critic's w (the minimiser of E_d[(A - psi w)^2]) is this value whatever states an online
  learner visits, while the plain gradient E_d[psi A] = 2 E_d[x^2] G_k scales with them.
- Optimum: G_k = 0 at the discounted Riccati gain K = gamma a b P / (r + gamma b^2 P), P the positive
  root of gamma b^2 P^2 + (r (1 - gamma a^2) - q gamma b^2) P - q r = 0 (from
  P = q + gamma a^2 P - (gamma a b P)^2 / (r + gamma b^2 P)); sigma only adds a constant to J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Composite, Unbounded

from rltorch.envs.batched import BatchedTorchEnv, _as_batch_size, _as_dtype, _as_max_steps
from rltorch.envs.spec import EnvCapabilities, StateSpace
from rltorch.errors import ConfigError, check_finite_action, check_positive

__all__ = ["ScalarLQR", "ScalarLQREnv"]


def _finite(value, name: str) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    return number


@dataclass(frozen=True)
class ScalarLQR:
    """x' = a x + b u + noise_std w, cost q x^2 + r u^2: the closed forms of the module docstring."""

    a: float
    b: float
    q: float
    r: float
    noise_std: float = 0.0

    def riccati(self, gamma: float) -> tuple[float, float]:
        """(P, K): the discounted Riccati solution and the optimal gain u = -K x."""
        a, b, q, r, g = self.a, self.b, self.q, self.r, float(gamma)
        if b == 0.0:
            raise ConfigError("the plant has b = 0: no gain controls it")
        linear = r * (1 - g * a * a) - q * g * b * b
        p = (-linear + math.sqrt(linear * linear + 4 * g * b * b * q * r)) / (2 * g * b * b)
        return p, g * a * b * p / (r + g * b * b * p)

    def _check(self, k: float, gamma: float) -> float:
        margin = 1 - float(gamma) * (self.a - self.b * float(k)) ** 2
        if not margin > 0:
            raise ConfigError(f"gain k={k} gives gamma (a - b k)^2 >= 1: the discounted cost is infinite")
        return margin

    def noise_variance(self, sigma: float) -> float:
        """s^2 = b^2 sigma^2 + noise_std^2: the variance x' receives under exploration sigma."""
        return self.b**2 * sigma**2 + self.noise_std**2

    def value(self, k: float, sigma: float, gamma: float) -> tuple[float, float]:
        """(P_k, c_k): V_k(x) = -(P_k x^2 + c_k)."""
        d = self._check(k, gamma)
        p = (self.q + self.r * k * k) / d
        return p, (self.r * sigma**2 + gamma * p * self.noise_variance(sigma)) / (1 - gamma)

    def objective(self, k: float, sigma: float, gamma: float, start_moment: float) -> float:
        """J(k) = -(P_k m_0 + c_k), m_0 = E x_0^2."""
        p, c = self.value(k, sigma, gamma)
        return -(p * start_moment + c)

    def g(self, k: float, gamma: float) -> float:
        """G_k = gamma P_k a b - k (r + gamma P_k b^2); zero at the Riccati gain."""
        p, _ = self.value(k, 0.0, gamma)
        return gamma * p * self.a * self.b - k * (self.r + gamma * p * self.b**2)

    def visits(self, k: float, sigma: float, gamma: float, start_moment: float) -> float:
        """S_k = sum_t gamma^t E[x_t^2]."""
        d = self._check(k, gamma)
        return (start_moment + gamma * self.noise_variance(sigma) / (1 - gamma)) / d

    def gradient(self, k: float, sigma: float, gamma: float, start_moment: float) -> float:
        """dJ/dk = 2 S_k G_k."""
        return 2 * self.visits(k, sigma, gamma, start_moment) * self.g(k, gamma)

    def fisher(self, k: float, sigma: float, gamma: float, start_moment: float) -> float:
        """F_k = sum_t gamma^t E[psi_t^2] = S_k / sigma^2."""
        return self.visits(k, sigma, gamma, start_moment) / sigma**2

    def natural_gradient(self, k: float, sigma: float, gamma: float) -> float:
        """F_k^-1 dJ/dk = 2 sigma^2 G_k (for every start distribution)."""
        return 2 * sigma**2 * self.g(k, gamma)


class ScalarLQREnv(BatchedTorchEnv):
    """x' = a x + b u + noise_std w, reward -(q x^2 + r u^2), |u| <= max_action (clipped).

    Starts x_0 ~ U[-start_high, start_high) (E x_0^2 = start_high^2 / 3); truncates at ``max_steps``,
    never terminates. The declared state box [-state_high, state_high] is what grid approximators
    cover (the plant itself is unbounded). ``dynamics(x, u)`` is the noise-free map; it is declared as
    the exact model only when ``noise_std == 0``, where it is the env's own step. Closed forms:
    :attr:`model` (:class:`ScalarLQR`).
    """

    _supports_set_state = True
    state_dim = 1

    def __init__(
        self,
        batch_size=(),
        *,
        a: float = 1.0,
        b: float = 1.0,
        q: float = 1.0,
        r: float = 1.0,
        noise_std: float = 0.0,
        max_action: float = 10.0,
        start_high: float = 1.0,
        state_high: float = 4.0,
        max_steps: int = 100,
        dtype=torch.float32,
        device="cpu",
        seed: int | None = None,
    ):
        self.model = ScalarLQR(
            _finite(a, "a"), _finite(b, "b"), check_positive(q, "q"), check_positive(r, "r"), float(noise_std)
        )
        if not (math.isfinite(self.model.noise_std) and self.model.noise_std >= 0):
            raise ConfigError(f"noise_std must be a finite number >= 0, got {noise_std!r}")
        self.max_action = check_positive(max_action, "max_action")
        self.start_high = float(start_high)
        if not (math.isfinite(self.start_high) and self.start_high >= 0):
            raise ConfigError(f"start_high must be a finite number >= 0, got {start_high!r}")
        self.state_high = check_positive(state_high, "state_high")
        super().__init__(device=device, batch_size=_as_batch_size(batch_size))
        self.max_steps = _as_max_steps(max_steps)
        self.dtype = _as_dtype(dtype)
        self._make_specs()
        self.rng = torch.Generator(device=self.device)
        self.set_seed(seed)

    def capabilities(self) -> EnvCapabilities:
        """The state box, snapshots, max_steps; the exact model ``dynamics`` when the plant is noise-free."""
        high = torch.tensor([self.state_high])
        state = StateSpace(-high, high, (), ("x",), nn.Identity(), lambda x: x)
        exact = self.dynamics if self.model.noise_std == 0 else None
        return EnvCapabilities(state=state, dynamics=exact, can_snapshot=True, episode_steps=self.max_steps)

    def _make_specs(self) -> None:
        shape = self.batch_size

        def state_entries():
            return {
                "state": Unbounded(shape=(*shape, 1), dtype=self.dtype, device=self.device),
                "step_count": Unbounded(shape=(*shape, 1), dtype=torch.int64, device=self.device),
            }

        self.observation_spec = Composite(
            observation=Unbounded(shape=(*shape, 1), dtype=self.dtype, device=self.device),
            **state_entries(),
            shape=shape,
        )
        self.state_spec = Composite(**state_entries(), shape=shape)
        self._set_control_specs(self.max_action)

    def _initial_state(self) -> torch.Tensor:
        sample = torch.rand((*self.batch_size, 1), generator=self.rng, device=self.device, dtype=self.dtype)
        return (2.0 * sample - 1.0) * self.start_high

    def dynamics(self, state: torch.Tensor, action: torch.Tensor):
        """The noise-free step of any batch: ([..., 1], [..., 1]) -> (a x + b u [..., 1], reward [..., 1])."""
        m = self.model
        u = action.clamp(-self.max_action, self.max_action)
        reward = -(m.q * state.square() + m.r * u.square())
        return m.a * state + m.b * u, reward

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        state = self._reset_state(tensordict, kwargs.get("set_state"))
        return self._reset_output(tensordict, observation=state.clone(), state=state)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        state, reward = self.dynamics(tensordict.get("state"), check_finite_action(tensordict.get("action")))
        if self.model.noise_std > 0:
            noise = torch.randn(state.shape, generator=self.rng, device=self.device, dtype=self.dtype)
            state = state + self.model.noise_std * noise
        return self._step_output(tensordict, observation=state.clone(), state=state, reward=reward)
