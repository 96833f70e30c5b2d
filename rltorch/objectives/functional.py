"""The two update rules of deck 001, written once as losses whose SGD step is the update.

With a learning rate alpha, one plain SGD step on

- ``standard_loss``:  1/2 (y - Q(x, a))^2, gives theta_{i,a} += alpha (y - Q(x, a)) phi_i(x),
  the standard (cooperative, gradient) rule of deck 001 and deck 000 slide 41;
- ``averaging_loss``: 1/2 sum_i w_i(x) (y - theta_{i,a})^2, gives
  theta_{i,a} += alpha (y - theta_{i,a}) w_i(x), deck 001's averaging rule with w = phi_bar.

The target y is held fixed (detached). Tabular Q-learning is either rule with one-hot features.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch
from torch import nn

from rltorch.choices import TARGETS
from rltorch.errors import check_choice


def standard_loss(q_taken: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1/2 (y - Q(x, a))^2 per sample."""
    return 0.5 * (target.detach() - q_taken).pow(2)


def averaging_loss(weights: torch.Tensor, theta_taken: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1/2 sum_i w_i(x) (y - theta_{i,a})^2 per sample; weights [..., N], theta_taken [..., N]."""
    return 0.5 * (weights * (target.detach().unsqueeze(-1) - theta_taken).pow(2)).sum(-1)


def bootstrap_value(
    next_q: torch.Tensor,
    kind: str = "q_learning",
    next_action=None,
    epsilon: float | torch.Tensor = 0.0,
    select_q: torch.Tensor | None = None,
) -> torch.Tensor:
    """The successor value in y = r + gamma * value(x').

    ``q_learning``: max_u' Q(x', u') (deck 000 slide 24), or Q(x', argmax select_q) for double Q;
    ``sarsa``: Q(x', u_{k+1}) with the action actually taken next (deck 001);
    ``expected_sarsa``: the expectation of Q(x', .) under epsilon-greedy.
    """
    check_choice(kind, "target", TARGETS)
    if kind == "sarsa":
        if next_action is None:
            raise ValueError("target='sarsa' needs the next action (key ('next', 'action'))")
        return next_q.gather(-1, next_action.unsqueeze(-1)).squeeze(-1)
    if kind == "expected_sarsa":
        eps = torch.as_tensor(epsilon, dtype=next_q.dtype)
        return (1 - eps) * next_q.max(-1).values + eps * next_q.mean(-1)
    if select_q is not None:
        return next_q.gather(-1, select_q.argmax(-1, keepdim=True)).squeeze(-1)
    return next_q.max(-1).values


def td_target(
    reward: torch.Tensor, next_value: torch.Tensor, terminated: torch.Tensor, gamma
) -> torch.Tensor:
    """y = r + gamma (1 - terminated) value(x'): terminal states accumulate nothing (deck 000 slide 12)."""
    return reward + gamma * (~terminated.bool()).to(reward.dtype) * next_value


@contextmanager
def held_fixed(*modules: nn.Module):
    """The trainable parameters of ``modules`` set to ``requires_grad=False`` inside the block: gradients
    still flow through these modules to their inputs, none is computed for their parameters (an actor
    step needs dQ/du, not dQ/dtheta; graphs built before the block keep their own edges)."""
    parameters = [p for module in modules for p in module.parameters() if p.requires_grad]
    for parameter in parameters:
        parameter.requires_grad_(False)
    try:
        yield
    finally:
        for parameter in parameters:
            parameter.requires_grad_(True)
