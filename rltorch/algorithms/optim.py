"""Optimizers of the algorithms: Adam or the decks' plain SGD, two stepped as one, one clipped step."""

from __future__ import annotations

import math

import torch

from rltorch.choices import LR_SCHEDULES, OPTIMIZER_KERNELS, OPTIMIZERS
from rltorch.errors import check_choice, check_positive, check_probability


def make_optimizer(
    name: str, parameters, lr: float, key: str = "algo.optimizer", kernels: str = "foreach"
) -> torch.optim.Optimizer:
    """Adam, or plain SGD (the decks' gradient step), at learning rate ``lr``, stepped by
    ``train.optimizer_kernels``:

    - ``foreach``: the multi-tensor kernels, bit-identical to the per-parameter loop and a quarter
      faster on CPU for large layers (0.61 -> 0.47 ms per Adam step of a 3 x 256 MLP, one thread);
    - ``fused``: one fused kernel per step, equal to ``foreach`` to round-off only (Adam's
      update is evaluated in another order: 3e-8 apart after 200 steps), 3.3 times faster for
      small networks (139 -> 42 us per Adam step of a 64 x 64 MLP, one thread).
    """
    check_choice(name, key, OPTIMIZERS)
    check_choice(kernels, "train.optimizer_kernels", OPTIMIZER_KERNELS)
    parameters = list(parameters)
    optimizer = torch.optim.Adam if name == "adam" else torch.optim.SGD
    return optimizer(parameters, lr=lr, **{kernels: True})


class LearningRateSchedule:
    """alpha_k = alpha_0 f(k / S) for every parameter group, alpha_0 its configured rate, k env steps:

        constant  f = 1
        linear    f = 1 + (end - 1) min(k / S, 1)                (Stable-Baselines3's linear schedule)
        cosine    f = end + (1 - end) (1 + cos(pi min(k / S, 1))) / 2   (SGDR without restarts)

    alpha_0 is kept in each group as ``initial_lr`` (as ``torch.optim.lr_scheduler`` does), so it
    travels with the optimizer's ``state_dict`` and a resumed run sets the same rates.
    """

    def __init__(self, schedule: str, end: float, steps: int, key: str = "algo.lr_schedule"):
        self.schedule = check_choice(schedule, f"{key}.schedule", LR_SCHEDULES)
        self.end = float(check_probability(end, f"{key}.end"))
        self.steps = int(check_positive(steps, f"{key}.steps"))

    @property
    def constant(self) -> bool:
        return self.schedule == "constant"

    def factor(self, env_steps: int) -> float:
        progress = min(max(int(env_steps), 0) / self.steps, 1.0)
        if self.schedule == "linear":
            return 1.0 + (self.end - 1.0) * progress
        if self.schedule == "cosine":
            return self.end + (1.0 - self.end) * 0.5 * (1.0 + math.cos(math.pi * progress))
        return 1.0

    def apply(self, optimizers, env_steps: int) -> float:
        """Set every group's rate for env step ``env_steps``; returns f."""
        factor = self.factor(env_steps)
        for optimizer in optimizers:
            for group in optimizer.param_groups:
                group.setdefault("initial_lr", group["lr"])
                group["lr"] = group["initial_lr"] * factor
        return factor


class HeadTrunkOptimizer:
    """Two optimizers stepped as one: one for the head theta, one for the trunk (``algo.head_*``).

    The averaging rule needs plain SGD on the head (Adam's per-coordinate scaling breaks the
    convex-combination step theta <- theta + alpha w (y - theta)), while the trunk trains best with
    Adam. Exposes the ``Optimizer`` methods the loop and checkpoints use.
    """

    def __init__(self, head: torch.optim.Optimizer, trunk: torch.optim.Optimizer | None):
        self.optimizers = [head] if trunk is None else [head, trunk]

    @property
    def param_groups(self) -> list[dict]:
        return [group for optimizer in self.optimizers for group in optimizer.param_groups]

    def zero_grad(self, set_to_none: bool = True) -> None:
        for optimizer in self.optimizers:
            optimizer.zero_grad(set_to_none=set_to_none)

    def step(self) -> None:
        for optimizer in self.optimizers:
            optimizer.step()

    def state_dict(self) -> dict:
        return {"optimizers": [optimizer.state_dict() for optimizer in self.optimizers]}

    def load_state_dict(self, state: dict) -> None:
        for optimizer, optimizer_state in zip(self.optimizers, state["optimizers"], strict=True):
            optimizer.load_state_dict(optimizer_state)


def head_trunk_optimizer(
    named_parameters,
    name: str,
    lr: float,
    head_name: str | None,
    head_lr: float | None,
    *,
    kernels: str = "foreach",
):
    """``name`` at ``lr`` for all parameters, or, with ``algo.head_optimizer`` / ``algo.head_lr`` set,
    a :class:`HeadTrunkOptimizer`: the head theta (every parameter outside a ``features`` module) at
    ``head_name`` / ``head_lr`` (null: ``name`` / ``lr``), the trunk (``features``) at ``name`` / ``lr``."""
    named_parameters = list(named_parameters)
    if head_name is None and head_lr is None:
        return make_optimizer(name, (p for _, p in named_parameters), lr, kernels=kernels)
    head_name = name if head_name is None else head_name
    check_choice(head_name, "algo.head_optimizer", OPTIMIZERS)
    head_lr = lr if head_lr is None else check_positive(head_lr, "algo.head_lr")
    head, trunk = [], []
    for parameter_name, parameter in named_parameters:
        (trunk if "features" in parameter_name.split(".") else head).append(parameter)
    return HeadTrunkOptimizer(
        make_optimizer(head_name, head, head_lr, "algo.head_optimizer", kernels),
        make_optimizer(name, trunk, lr, kernels=kernels) if trunk else None,
    )


def optimizer_step(optimizer, loss: torch.Tensor, parameters: list[torch.Tensor], grad_clip) -> torch.Tensor:
    """zero_grad, backward, clip the global gradient norm (``grad_clip``; None: no clipping), step."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip is not None:
        norm = torch.nn.utils.clip_grad_norm_(parameters, float(grad_clip))
    else:
        grads = [p.grad.norm() for p in parameters if p.grad is not None]
        norm = torch.linalg.vector_norm(torch.stack(grads)) if grads else torch.zeros(())
    optimizer.step()
    return norm.detach()
