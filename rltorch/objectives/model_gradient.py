"""The model-based actor gradient: the action-value of a one-step lookahead through a model of the
system, whose dQ/du the actor follows instead of the critic's (deck 000 slide 57, "learn a model of
the system to ... improve gradient updates"; SVG(1), Heess et al. 2015, "Learning continuous control
policies by stochastic value gradients").

With the model (z', r) = f(z, u) (:mod:`rltorch.models.dynamics`) and a state value V,

    Q_f(z, u) = s r_f(z, u) + gamma V(z'_f(z, u)),

where s is the reward scale the model's rewards need (1 for a model learned from the stored, scaled
rewards). The actor maximises mean_k Q_f(z_k, u_k) with u_k = h(z_k) (DDPG / TD3) or the
reparameterised u_k = mid + half tanh(mu(z_k) + sigma(z_k) eps_k) (SAC), so its step is

    dJ/dvartheta = mean_k [dr_f/du + gamma dV/dz' dz'_f/du]_k du_k/dvartheta,

the value gradient carried through the model's predicted next state and reward. V is the learner's
critic read as a state value, V(z') = Q_1(z', h(z')) (DDPG / TD3) or the soft value
min_j Q_j(z', u') - alpha log pi(u'|z'), u' ~ pi(.|z') (SAC); the model, the critics and the actor
(inside V) are held fixed (:func:`~rltorch.objectives.functional.held_fixed`), so only the path
through u_k moves vartheta. The model predicts its mean (an ensemble: the members' mean). Plants
that terminate are refused where the model is built (z' is never terminal here).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn


class ModelActionValue:
    """Q_f(z, u) = s r_f(z, u) + gamma V(encode(z'_f(z, u))) [B, 1] (module docstring).

    ``model``: (z, u) -> (z' [B, d], r [B, 1]) on the stored observations (``observation_key``);
    ``value``: V of the networks' input [B, 1]; ``encode``: observation -> the networks' input
    (identity, or the input normaliser). Not an ``nn.Module``: it holds the learner's own modules,
    which the learner checkpoints.
    """

    def __init__(
        self,
        model: nn.Module,
        value: Callable[[torch.Tensor], torch.Tensor],
        *,
        gamma: float,
        reward_scale: float = 1.0,
        observation_key: str = "observation",
        encode: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ):
        self.model, self.value = model, value
        self.gamma, self.reward_scale = float(gamma), float(reward_scale)
        self.observation_key = observation_key
        self.encode = encode

    def modules(self) -> list[nn.Module]:
        """What the lookahead reads whose parameters the actor step holds fixed (the model)."""
        return [self.model]

    def __call__(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        next_observation, reward = self.model(observation, action)
        if self.encode is not None:
            next_observation = self.encode(next_observation)
        return self.reward_scale * reward.to(action.dtype) + self.gamma * self.value(next_observation)
