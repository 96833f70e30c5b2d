"""Linear heads on a feature map: Q(x, u_j; theta) = phi(x)^T theta_j (deck 000 slide 40).

One parameterization serves every case: the tabular Q-table (one-hot phi), fuzzy / RBF / CMAC
approximators (fixed phi), and neural networks (learned phi, :class:`MLPFeatures`). ``ensemble``
adds leading parameter dimensions, so E independent learners share one tensor op: theta has
shape [*ensemble, N, M] and an input batch [..., *ensemble, d] gives Q [..., *ensemble, M].
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from rltorch.approximators.features import FeatureMap
from rltorch.choices import INITS, SQUASHES
from rltorch.errors import ConfigError, check_action_index, check_choice


class LinearHead(nn.Module):
    """y(x) = phi(x)^T theta, theta in R^{N x M} (per ensemble member)."""

    def __init__(
        self,
        features: FeatureMap,
        out_dim: int,
        *,
        ensemble: Sequence[int] = (),
        init: str = "zeros",
        init_low: float = 0.0,
        init_high: float = 1.0,
        init_std: float = 0.01,
    ):
        super().__init__()
        if int(out_dim) < 1:
            raise ConfigError(f"out_dim must be >= 1, got {out_dim}")
        check_choice(init, "init", INITS)
        self.features = features
        self.ensemble = tuple(int(e) for e in ensemble)
        shape = self.ensemble + (features.num_features, int(out_dim))
        theta = torch.zeros(shape)
        if init == "uniform":
            theta.uniform_(float(init_low), float(init_high))
        elif init == "normal":
            theta.normal_(0.0, float(init_std))
        self.theta = nn.Parameter(theta)

    @property
    def num_features(self) -> int:
        return self.theta.shape[-2]

    @property
    def out_dim(self) -> int:
        return self.theta.shape[-1]

    def set_theta(self, theta: torch.Tensor) -> None:
        """Replace the parameters, checking that their shape matches [*ensemble, N, M]."""
        if theta.shape != self.theta.shape:
            raise ConfigError(
                f"theta must have shape {tuple(self.theta.shape)} (ensemble, features, outputs), "
                f"got {tuple(theta.shape)}"
            )
        with torch.no_grad():
            self.theta.copy_(theta)

    def head(self, phi: torch.Tensor) -> torch.Tensor:
        """phi^T theta, always in float32 or wider: under ``train.precision=bf16`` the features are
        bfloat16 but the outputs keep their resolution (bfloat16 would round Q = -20 to 0.125)."""
        if torch.is_autocast_enabled(phi.device.type):
            with torch.autocast(phi.device.type, enabled=False):
                return self.head(phi.to(self.theta.dtype))
        theta = self.theta
        if phi.shape[-1] != theta.shape[-2]:
            raise ConfigError(f"features have {phi.shape[-1]} entries but theta expects {self.num_features}")
        if theta.dim() == 2:
            return phi @ theta  # the same matrix product as the ensemble form below, one kernel call less
        return (phi.unsqueeze(-2) @ theta).squeeze(-2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


class LinearQ(LinearHead):
    """Q(x, u_j) = sum_i phi_i(x) theta_{i,j} for M discrete actions (deck 000 slide 40)."""

    def __init__(self, features: FeatureMap, num_actions: int, **kwargs):
        super().__init__(features, num_actions, **kwargs)

    @property
    def num_actions(self) -> int:
        return self.out_dim

    def theta_of(self, action: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
        """theta_{., a} for each sample: [*batch, N], batch ending in the ensemble dims."""
        check_action_index(action, self.num_actions)
        theta = self.theta.expand(tuple(batch_shape) + self.theta.shape[len(self.ensemble) :])
        index = action.reshape(tuple(batch_shape) + (1, 1)).expand(
            tuple(batch_shape) + (self.num_features, 1)
        )
        return theta.gather(-1, index).squeeze(-1)


class LinearV(LinearHead):
    """V(x; theta) = phi(x)^T theta, the critic of deck 000 slide 48."""

    def __init__(self, features: FeatureMap, **kwargs):
        super().__init__(features, 1, **kwargs)


class LinearPolicy(LinearHead):
    """h(x; vartheta) inside the action bounds (deck 000 slide 47).

    ``squash="clip"``: h = clip(phi(x)^T vartheta, low, high), linear in vartheta as in the deck;
    ``squash="tanh"``: h = mid + half * tanh(phi(x)^T vartheta), smooth at the bounds (what a
    gradient through dQ/du needs). :meth:`unclipped` is the mean before clipping: the actor rules
    regress it toward the explored action, so a mean outside the bounds still gets a gradient.
    ``odd``: z(x) = (phi(x) - phi(-x))^T vartheta / 2, so h(-x) = -h(x) exactly (symmetric bounds):
    the mirror image of every state gets the mirrored action, and h(0) = 0.
    """

    def __init__(
        self,
        features: FeatureMap,
        action_low,
        action_high,
        *,
        squash: str = "clip",
        odd: bool = False,
        **kwargs,
    ):
        low = torch.as_tensor(action_low, dtype=torch.get_default_dtype()).reshape(-1)
        high = torch.as_tensor(action_high, dtype=torch.get_default_dtype()).reshape(-1)
        if low.shape != high.shape or not (high > low).all():
            raise ConfigError(f"action bounds need low < high, got low={low.tolist()} high={high.tolist()}")
        check_choice(squash, "actor_squash", SQUASHES)
        if odd and not torch.equal(low, -high):
            raise ConfigError(
                f"actor_odd needs action bounds symmetric about 0, got low={low.tolist()} high={high.tolist()}"
            )
        super().__init__(features, low.numel(), **kwargs)
        self.squash, self.odd = squash, bool(odd)
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.register_buffer("action_mid", (high + low) / 2, persistent=False)
        self.register_buffer("action_half", (high - low) / 2, persistent=False)

    def unclipped(self, x):
        z = super().forward(x)
        if self.odd:
            z = (z - super().forward(-x)) / 2
        if self.squash == "tanh":
            return self.action_mid + self.action_half * torch.tanh(z)
        return z

    def forward(self, x):
        return torch.clamp(self.unclipped(x), self.action_low, self.action_high)
