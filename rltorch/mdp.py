"""Finite Markov decision processes, handed from environments to the planning code.

Deck 001, "Markov Decision Problems": S states, A actions, P(i, a, j) the probability of a step
from i to j under a, R(i, a, j) its reward. Transitions are stored sparsely, as K successor slots
per (s, a): ``next_state[s, a, k]`` reached with ``prob[s, a, k]`` and reward ``reward[s, a, k]``.
Deterministic models (the cleaning robot, the maze) have K = 1; any dense P converts with
:meth:`FiniteMDP.from_dense`. Terminal states are absorbing and collect no reward (deck 000,
slide 12): their value is 0 by definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rltorch.errors import ConfigError


@dataclass(frozen=True)
class FiniteMDP:
    next_state: torch.Tensor
    prob: torch.Tensor
    reward: torch.Tensor
    terminal: torch.Tensor
    start_states: torch.Tensor | None = None
    state_names: tuple[str, ...] | None = None
    action_names: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.next_state.ndim != 3:
            raise ConfigError(f"next_state must have shape [S, A, K], got {tuple(self.next_state.shape)}")
        shape = self.next_state.shape
        for name in ("prob", "reward"):
            if getattr(self, name).shape != shape:
                raise ConfigError(
                    f"{name} must have the shape of next_state {tuple(shape)}, "
                    f"got {tuple(getattr(self, name).shape)}"
                )
        if self.terminal.shape != (shape[0],):
            raise ConfigError(f"terminal must have shape [{shape[0]}], got {tuple(self.terminal.shape)}")
        if int(self.next_state.min()) < 0 or int(self.next_state.max()) >= shape[0]:
            raise ConfigError(f"next_state entries must be in 0..{shape[0] - 1}")
        if (self.prob < 0).any():
            raise ConfigError("prob must be nonnegative")
        row_sums = self.prob.sum(-1)
        if not torch.allclose(row_sums, torch.ones_like(row_sums), atol=1e-5):
            worst = int((row_sums - 1).abs().argmax())
            s, a = divmod(worst, shape[1])
            raise ConfigError(
                f"transition probabilities of (state {s}, action {a}) sum to "
                f"{float(row_sums[s, a]):.6f}, not 1"
            )

    @property
    def num_states(self) -> int:
        return self.next_state.shape[0]

    @property
    def num_actions(self) -> int:
        return self.next_state.shape[1]

    @property
    def nonterminal(self) -> torch.Tensor:
        return ~self.terminal

    @classmethod
    def from_dense(cls, P: torch.Tensor, R: torch.Tensor, terminal: torch.Tensor, **kwargs):
        """Build from dense P[s, a, s'] and R[s, a, s'] (deck 001's P(i, a, j), R(i, a, j))."""
        if P.ndim != 3 or P.shape[0] != P.shape[2]:
            raise ConfigError(f"P must have shape [S, A, S], got {tuple(P.shape)}")
        if R.shape != P.shape:
            raise ConfigError(f"R must have the shape of P {tuple(P.shape)}, got {tuple(R.shape)}")
        k = max(int((P > 0).sum(-1).max()), 1)
        prob, next_state = P.topk(k, dim=-1)
        reward = R.gather(-1, next_state)
        return cls(
            next_state=next_state,
            prob=prob.to(torch.get_default_dtype()),
            reward=reward.to(torch.get_default_dtype()),
            terminal=terminal.bool(),
            **kwargs,
        )

    @classmethod
    def deterministic(cls, next_state: torch.Tensor, reward: torch.Tensor, terminal, **kwargs):
        """x' = f(x, u), r = rho(x, u), both given as [S, A] tables (deck 000, slide 12)."""
        return cls(
            next_state=next_state.long().unsqueeze(-1),
            prob=torch.ones(next_state.shape + (1,)),
            reward=reward.to(torch.get_default_dtype()).unsqueeze(-1),
            terminal=torch.as_tensor(terminal, dtype=torch.bool),
            **kwargs,
        )

    def dense(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Dense P[s, a, s'] and expected-reward-weighted R[s, a, s']."""
        S, A, _ = self.next_state.shape
        P = torch.zeros(S, A, S).scatter_add_(-1, self.next_state, self.prob)
        R = torch.zeros(S, A, S).scatter_(-1, self.next_state, self.reward)
        return P, R

    def expected_reward(self) -> torch.Tensor:
        """rho(s, a) = sum_s' P(s, a, s') R(s, a, s'), zero in terminal states."""
        rho = (self.prob * self.reward).sum(-1)
        return rho.masked_fill(self.terminal.unsqueeze(-1), 0.0)

    def backup(self, values: torch.Tensor, gamma) -> torch.Tensor:
        """Q[..., s, a] = sum_s' P(s, a, s') (R(s, a, s') + gamma V[..., s']), V(terminal) = 0.

        ``values`` has shape [..., S]; ``gamma`` is a float or a tensor broadcasting to [...].
        The Bellman backup of deck 001 ("value iteration"), batched over any leading dimensions.
        """
        gamma = torch.as_tensor(gamma, dtype=values.dtype)
        live = values.masked_fill(self.terminal, 0.0)
        successor = live[..., self.next_state]
        gamma = gamma.reshape(gamma.shape + (1, 1, 1))
        q = (self.prob * (self.reward + gamma * successor)).sum(-1)
        return q.masked_fill(self.terminal.unsqueeze(-1), 0.0)

    def sample(self, state: torch.Tensor, action: torch.Tensor, generator=None):
        """Draw s' ~ P(s, a, .) for a batch; returns (next_state, reward, terminated)."""
        probs = self.prob[state, action]
        slot = torch.multinomial(probs.reshape(-1, probs.shape[-1]), 1, generator=generator)
        slot = slot.reshape(state.shape)
        next_state = self.next_state[state, action, slot]
        reward = self.reward[state, action, slot].masked_fill(self.terminal[state], 0.0)
        next_state = torch.where(self.terminal[state], state, next_state)
        return next_state, reward, self.terminal[next_state]
