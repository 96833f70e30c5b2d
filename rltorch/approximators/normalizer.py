"""Running normalisation of network inputs (the HER baselines' ``Normalizer``, Andrychowicz et al. 2017)."""

from __future__ import annotations

import torch
from torch import nn

from rltorch.errors import ConfigError


class RunningNorm(nn.Module):
    """x -> clip((x - mean) / std, -clip, clip), per dimension, over every x given to :meth:`update`.

    mean = sum x / n, std = sqrt(max(eps^2, sum x^2 / n - mean^2)) (eps = 0.01, clip = 5 in the
    HER baselines). The sums are float64 buffers, so the statistics are in ``state_dict()`` and a
    resumed run continues them exactly; before the first update the map is the identity.
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-2):
        super().__init__()
        if int(dim) < 1:
            raise ConfigError(f"RunningNorm needs dim >= 1, got {dim}")
        if not clip > 0 or not eps > 0:
            raise ConfigError(f"RunningNorm needs clip > 0 and eps > 0, got clip={clip}, eps={eps}")
        self.dim, self.clip, self.eps = int(dim), float(clip), float(eps)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("total", torch.zeros(self.dim, dtype=torch.float64))
        self.register_buffer("total_sq", torch.zeros(self.dim, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(self.dim))
        self.register_buffer("std", torch.ones(self.dim))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().reshape(-1, self.dim).to(self.total)
        if not torch.isfinite(x).all():
            raise ValueError("RunningNorm.update got non-finite inputs")
        self.count += x.shape[0]
        self.total += x.sum(0)
        self.total_sq += x.square().sum(0)
        mean = self.total / self.count
        var = (self.total_sq / self.count - mean.square()).clamp_min(self.eps**2)
        self.mean.copy_(mean)
        self.std.copy_(var.sqrt())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-self.clip, self.clip)

    def extra_repr(self) -> str:
        return f"dim={self.dim}, clip={self.clip}, eps={self.eps}"
