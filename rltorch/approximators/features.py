"""Feature maps phi: X -> [0, inf)^N (deck 000 slide 38, deck 001 "linear function approximators").

Every map is a batched ``nn.Module``: ``forward(x[..., d]) -> phi[..., N]``. ``groups`` partitions
the features into sets that are never active together (the tilings of a CMAC, the single group of
a one-hot code); the in-place sample-based DP sweeps group by group. Fixed maps have no
parameters; :class:`MLPFeatures` is the learned trunk that makes a linear head a neural network.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn

from rltorch.choices import ACTIVATIONS as ACTIVATION_NAMES
from rltorch.choices import OUTPUTS
from rltorch.errors import ConfigError, check_choice, check_last_dim, check_positive


def _as_vector(values, name: str) -> torch.Tensor:
    vector = torch.as_tensor(values, dtype=torch.get_default_dtype()).reshape(-1)
    if vector.numel() == 0:
        raise ConfigError(f"{name} must have at least one entry")
    return vector


def _grid_bounds(low, high) -> tuple[torch.Tensor, torch.Tensor]:
    low, high = _as_vector(low, "low"), _as_vector(high, "high")
    if low.shape != high.shape:
        raise ConfigError(f"low and high must have the same length, got {low.numel()} and {high.numel()}")
    if not (high > low).all():
        raise ConfigError(
            f"high must exceed low in every dimension, got low={low.tolist()} high={high.tolist()}"
        )
    return low, high


def _per_dim_counts(counts, dims: int, name: str, minimum: int) -> list[int]:
    counts = [counts] * dims if isinstance(counts, int) else [int(c) for c in counts]
    if len(counts) != dims or any(c < minimum for c in counts):
        raise ConfigError(f"{name} must be an int >= {minimum} or {dims} such ints, got {counts}")
    return counts


class FeatureMap(nn.Module):
    """Base class: ``num_features`` outputs, an input of ``in_dim`` values (0 for an index)."""

    num_features: int
    in_dim: int

    @property
    def groups(self) -> list[torch.Tensor]:
        return [torch.tensor([i]) for i in range(self.num_features)]

    @property
    def normalized(self) -> bool:
        """True when features are nonnegative and sum to 1 in every state (deck 001's phi_bar)."""
        return False

    def _check_input(self, x: torch.Tensor) -> torch.Tensor:
        if self.in_dim:
            check_last_dim(x, self.in_dim, "observation")
        return x.to(torch.get_default_dtype())


class OneHot(FeatureMap):
    """phi_i(x) = [x = i]: the tabular representation as a linear one (deck 000 slide 29)."""

    in_dim = 0

    def __init__(self, num_states: int):
        super().__init__()
        if int(num_states) < 1:
            raise ConfigError(f"num_states must be >= 1, got {num_states}")
        self.num_features = int(num_states)

    @property
    def groups(self):
        return [torch.arange(self.num_features)]

    @property
    def normalized(self):
        return True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dtype.is_floating_point:
            if x.shape[-1:] == (1,):
                x = x.squeeze(-1)
            x = x.round().long()
        if x.numel() and (int(x.min()) < 0 or int(x.max()) >= self.num_features):
            raise ConfigError(
                f"state index must be in 0..{self.num_features - 1}, got [{int(x.min())}, {int(x.max())}]"
            )
        return nn.functional.one_hot(x, self.num_features).to(torch.get_default_dtype())


class IdentityFeatures(FeatureMap):
    """phi(x) = x, optionally with a constant 1 appended (deck 001's divergence example: phi(s) = s)."""

    def __init__(self, in_dim: int, bias: bool = False):
        super().__init__()
        self.in_dim = int(in_dim)
        self.bias = bool(bias)
        self.num_features = self.in_dim + int(self.bias)

    def forward(self, x):
        x = self._check_input(x)
        if self.bias:
            x = torch.cat([x, torch.ones_like(x[..., :1])], -1)
        return x


class FuzzyGrid(FeatureMap):
    """Triangular fuzzy partition on a grid (deck 000 slide 38).

    Per dimension d the membership of core c_k is the hat that is 1 at c_k and falls linearly to 0
    at its neighbours c_{k-1} and c_{k+1}; phi_i(x) is the product over dimensions, so
    sum_i phi_i(x) = 1 and phi is already normalized. Inputs outside [low, high] are clamped to the
    border cores. ``core_power`` p_d spaces dimension d's cores as c = mid + half sign(u) |u|^p
    over u evenly spaced in [-1, 1]: p = 1 is the even grid, p > 1 packs the cores around the
    box's middle (an upright pendulum's theta = 0) and spreads them toward its borders.
    """

    def __init__(self, low, high, num_points: int | Sequence[int] = 5, core_power=1.0):
        super().__init__()
        low, high = _grid_bounds(low, high)
        self.in_dim = low.numel()
        counts = _per_dim_counts(num_points, self.in_dim, "num_points", 2)
        powers = (
            [float(core_power)] * self.in_dim if isinstance(core_power, int | float) else list(core_power)
        )
        if len(powers) != self.in_dim or not all(math.isfinite(p) and p > 0 for p in map(float, powers)):
            raise ConfigError(
                f"core_power must be a number > 0 or {self.in_dim} such numbers, got {core_power!r}"
            )
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.register_buffer("spacing", (high - low) / (torch.tensor(counts) - 1))
        mid, half = (high + low) / 2, (high - low) / 2
        for d, (count, power) in enumerate(zip(counts, powers, strict=True)):
            if float(power) == 1.0:  # the even grid: one hat width, the spacing
                cores = low[d] + self.spacing[d] * torch.arange(count)
                self.register_buffer(f"cores_{d}", cores, persistent=False)
                continue
            u = torch.linspace(-1.0, 1.0, count, dtype=low.dtype)
            cores = mid[d] + half[d] * u.sign() * u.abs() ** float(power)
            cores[0], cores[-1] = low[d], high[d]
            gaps = cores[1:] - cores[:-1]
            self.register_buffer(f"cores_{d}", cores, persistent=False)
            # the widths of each core's hat below and above it (a border core's outer one is never used)
            self.register_buffer(f"below_{d}", torch.cat([gaps[:1], gaps]), persistent=False)
            self.register_buffer(f"above_{d}", torch.cat([gaps, gaps[-1:]]), persistent=False)
        self.counts = counts
        self.core_power = [float(p) for p in powers]
        self.num_features = math.prod(counts)

    @property
    def normalized(self):
        return True

    def forward(self, x):
        x = self._check_input(x)
        x = torch.minimum(torch.maximum(x, self.low), self.high)
        membership = None
        for d in range(len(self.counts)):
            cores = getattr(self, f"cores_{d}")
            offset = x[..., d : d + 1] - cores
            if self.core_power[d] == 1.0:
                width = self.spacing[d]
            else:
                width = torch.where(offset < 0, getattr(self, f"below_{d}"), getattr(self, f"above_{d}"))
            hats = (1 - offset.abs() / width).clamp_min(0)
            membership = (
                hats if membership is None else (membership.unsqueeze(-1) * hats.unsqueeze(-2)).flatten(-2)
            )
        return membership


class RBFGrid(FeatureMap):
    """Gaussian radial basis functions on a grid of centres (deck 000 slide 38, slide 45).

    phi_i(x) = exp(-1/2 sum_d ((x_d - c_{i,d}) / width_d)^2); ``width`` defaults to the grid
    spacing. Dimensions listed in ``periodic`` (angles) measure x_d - c_d wrapped to one period.
    ``normalized=True`` returns phi / sum(phi).
    """

    def __init__(
        self,
        low,
        high,
        num_centers: int | Sequence[int] = 5,
        width=None,
        periodic: Sequence[int] = (),
        normalized: bool = False,
    ):
        super().__init__()
        low, high = _grid_bounds(low, high)
        self.in_dim = low.numel()
        counts = _per_dim_counts(num_centers, self.in_dim, "num_centers", 1)
        axes = []
        for d, count in enumerate(counts):
            if d in periodic:
                axes.append(low[d] + (high[d] - low[d]) * torch.arange(count) / count)
            else:
                axes.append(torch.linspace(float(low[d]), float(high[d]), count))
        spacing = torch.stack(
            [(high[d] - low[d]) / (c if d in periodic else max(c - 1, 1)) for d, c in enumerate(counts)]
        )
        if width is None:
            width_vec = spacing
        else:
            width_vec = _as_vector(width, "width").expand(self.in_dim).clone()
            for w in width_vec.tolist():
                check_positive(w, "width")
        bad = [d for d in periodic if not 0 <= d < self.in_dim]
        if bad:
            raise ConfigError(f"periodic dimensions must be in 0..{self.in_dim - 1}, got {list(periodic)}")
        centers = torch.cartesian_prod(*axes).reshape(-1, self.in_dim)
        self.register_buffer("centers", centers)
        self.register_buffer("width", width_vec)
        self.register_buffer(
            "period",
            torch.where(
                torch.tensor([d in periodic for d in range(self.in_dim)]), high - low, torch.zeros_like(low)
            ),
        )
        self._normalized = bool(normalized)
        self.num_features = centers.shape[0]

    @property
    def normalized(self):
        return self._normalized

    def forward(self, x):
        x = self._check_input(x)
        diff = x.unsqueeze(-2) - self.centers
        period = self.period.expand_as(diff)
        wrapped = torch.remainder(diff + period / 2, period.clamp_min(1e-30)) - period / 2
        diff = torch.where(period > 0, wrapped, diff)
        phi = torch.exp(-0.5 * (diff / self.width).pow(2).sum(-1))
        if self._normalized:
            phi = phi / phi.sum(-1, keepdim=True).clamp_min(1e-30)
        return phi


class TileCoding(FeatureMap):
    """CMAC / tile coding (deck 001, "Experimental results"): binary features, one per tile.

    Each tiling covers some input dimensions with ``tiles`` equal intervals of [low, high] per
    dimension, shifted by an offset; a state activates exactly one tile per tiling.
    ``tilings`` is either an int T (T tilings over all dimensions, offset by t/T of a tile, the
    classic CMAC) or a list of dimension lists (one unshifted tiling per list: deck 001's maze uses
    ``[[0], [1]]``, one tiling on x and one on y). Each tiling is one feature group.
    """

    def __init__(
        self, low, high, tiles: int | Sequence[int] = 10, tilings: int | Sequence[Sequence[int]] = 1
    ):
        super().__init__()
        low, high = _grid_bounds(low, high)
        self.in_dim = low.numel()
        counts = torch.tensor(_per_dim_counts(tiles, self.in_dim, "tiles", 1))
        if isinstance(tilings, int):
            if tilings < 1:
                raise ConfigError(f"tilings must be >= 1, got {tilings}")
            specs = [(list(range(self.in_dim)), t / tilings) for t in range(tilings)]
        else:
            specs = [(list(dims), 0.0) for dims in tilings]
            for dims, _ in specs:
                if not dims or any(not 0 <= d < self.in_dim for d in dims) or len(set(dims)) != len(dims):
                    raise ConfigError(
                        f"each tiling must list distinct dimensions in 0..{self.in_dim - 1}, got {list(tilings)}"
                    )
        self.register_buffer("low", low)
        self.register_buffer("width", (high - low) / counts)
        self.tilings = []
        start = 0
        for dims, offset in specs:
            sizes = [int(counts[d]) + (1 if offset > 0 else 0) for d in dims]
            strides = [math.prod(sizes[i + 1 :]) for i in range(len(sizes))]
            self.tilings.append((dims, offset, sizes, strides, start))
            start += math.prod(sizes)
        self.num_features = start

    @property
    def groups(self):
        return [torch.arange(s, s + math.prod(sizes)) for _, _, sizes, _, s in self.tilings]

    def active_indices(self, x: torch.Tensor) -> torch.Tensor:
        """Index of the active tile in each tiling: [..., num_tilings]."""
        x = self._check_input(x)
        scaled = (x - self.low) / self.width
        indices = []
        for dims, offset, sizes, strides, start in self.tilings:
            flat = torch.full(x.shape[:-1], start, dtype=torch.long)
            for d, size, stride in zip(dims, sizes, strides):
                cell = torch.floor(scaled[..., d] + offset).long().clamp(0, size - 1)
                flat = flat + cell * stride
            indices.append(flat)
        return torch.stack(indices, -1)

    def forward(self, x):
        active = self.active_indices(x)
        phi = torch.zeros(active.shape[:-1] + (self.num_features,))
        return phi.scatter_(-1, active, 1.0)


class WrappedFeatures(FeatureMap):
    """A feature map built on another one: same size and groups (subclasses change the values)."""

    def __init__(self, base: FeatureMap, in_dim: int | None = None):
        super().__init__()
        self.base = base
        self.in_dim = base.in_dim if in_dim is None else int(in_dim)
        self.num_features = base.num_features

    @property
    def groups(self):
        return self.base.groups

    @property
    def normalized(self):
        return self.base.normalized


class Normalized(WrappedFeatures):
    """phi_bar_i(x) = phi_i(x) / sum_j phi_j(x) (deck 001, "Averaging RL with linear FAs")."""

    @property
    def normalized(self):
        return True

    def forward(self, x):
        phi = self.base(x)
        return phi / phi.sum(-1, keepdim=True).clamp_min(1e-30)


class OnInput(WrappedFeatures):
    """phi(x) = base(g(x)): a feature map read through an input transform g (e.g. observation -> state)."""

    def __init__(self, base: FeatureMap, transform: nn.Module, in_dim: int):
        super().__init__(base, in_dim)
        self.transform = transform

    def forward(self, x):
        return self.base(self.transform(x))


ACTIVATIONS = dict(zip(ACTIVATION_NAMES, (nn.ReLU, nn.Tanh, nn.ELU, nn.Softplus), strict=True))


class MLPFeatures(FeatureMap):
    """A learned trunk x -> phi(x; w): the hidden layers of a feed-forward network.

    ``output`` is the last hidden layer's nonlinearity. ``softmax`` and ``normalized_relu``
    (relu(z) / sum relu(z)) give nonnegative weights that sum to 1, the trunk of the averaging
    network (README, "Averaging RL for feed-forward networks"); the others are ordinary trunks.
    ``temperature`` divides the logits of the softmax.
    """

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: str = "relu",
        output: str | None = None,
        temperature: float = 1.0,
    ):
        super().__init__()
        check_choice(activation, "activation", ACTIVATIONS)
        output = activation if output is None else output
        check_choice(output, "output", OUTPUTS)
        hidden = [int(h) for h in hidden]
        if not hidden or any(h < 1 for h in hidden):
            raise ConfigError(f"hidden must list positive layer sizes, got {hidden}")
        self.in_dim = int(in_dim)
        layers: list[nn.Module] = []
        sizes = [self.in_dim, *hidden]
        for i, (a, b) in enumerate(itertools.pairwise(sizes)):
            layers.append(nn.Linear(a, b))
            if i < len(hidden) - 1:
                layers.append(ACTIVATIONS[activation]())
        self.net = nn.Sequential(*layers)
        self.output = output
        self.output_activation = ACTIVATIONS[output]() if output in ACTIVATIONS else None
        self.temperature = check_positive(temperature, "temperature")
        self.num_features = hidden[-1]

    @property
    def normalized(self):
        return self.output in ("softmax", "normalized_relu")

    def forward(self, x):
        z = self.net(self._check_input(x))
        if self.output == "softmax":
            return torch.softmax(z / self.temperature, -1)
        if self.output == "normalized_relu":
            z = torch.relu(z) + 1e-6
            return z / z.sum(-1, keepdim=True)
        return self.output_activation(z)


class PrototypeFeatures(FeatureMap):
    """A normalised RBF network on a learned embedding: the averaging trunk with local prototypes.

    w_i(x) = softmax_i(-||e(x) - c_i||^2 / (2 s_i^2 T)) over the prototypes' centres c_i and widths
    s_i (both trainable), e an MLP embedding (``hidden`` empty: e = x). ``top_k`` > 0 keeps the k
    largest weights and renormalises them (sparse averaging). w_i >= 0 and sum_i w_i = 1, so
    Q(x, u) = sum_i w_i(x) theta_{i,u} is a convex combination of the head (deck 001's averager;
    README, "Averaging RL for feed-forward networks").

    Training schedule, read by :class:`~rltorch.objectives.ApproxQLoss` at update k
    (:meth:`set_progress`): T_k = T (T_end / T)^min(k / K, 1) with K = ``temperature_updates``
    (``temperature_end`` None: T_k = T); the trunk trains during the first ``trunk_updates``
    updates only (0: always), after which w is a fixed normalised feature map; ``load_balance``
    lambda adds lambda (N sum_i wbar_i^2 - 1) >= 0 to the trunk's loss, wbar the batch mean of w
    (0 exactly when every prototype gets the same mean weight). ``bounded``: e = tanh(MLP(x)) stays
    in [-1, 1]^d, the box the centres start in.
    """

    def __init__(
        self,
        in_dim: int,
        num_prototypes: int = 256,
        hidden: Sequence[int] = (64,),
        embedding_dim: int = 2,
        activation: str = "relu",
        width: float = 0.1,
        temperature: float = 1.0,
        top_k: int = 0,
        temperature_end: float | None = None,
        temperature_updates: int = 10_000,
        trunk_updates: int = 0,
        load_balance: float = 0.0,
        bounded: bool = False,
    ):
        super().__init__()
        check_choice(activation, "activation", ACTIVATIONS)
        if int(num_prototypes) < 2:
            raise ConfigError(f"num_prototypes must be >= 2, got {num_prototypes}")
        if int(embedding_dim) < 1:
            raise ConfigError(f"embedding_dim must be >= 1, got {embedding_dim}")
        if not 0 <= int(top_k) <= int(num_prototypes):
            raise ConfigError(f"top_k must be in 0..num_prototypes ({num_prototypes}), got {top_k}")
        hidden = [int(h) for h in hidden]
        if any(h < 1 for h in hidden):
            raise ConfigError(f"hidden must list positive layer sizes, got {hidden}")
        self.in_dim = int(in_dim)
        self.temperature = self.temperature_start = check_positive(temperature, "temperature")
        self.temperature_end = (
            self.temperature
            if temperature_end is None
            else check_positive(temperature_end, "temperature_end")
        )
        if int(temperature_updates) < 1:
            raise ConfigError(f"temperature_updates must be >= 1, got {temperature_updates}")
        if int(trunk_updates) < 0:
            raise ConfigError(f"trunk_updates must be >= 0, got {trunk_updates}")
        if not float(load_balance) >= 0 or not math.isfinite(float(load_balance)):
            raise ConfigError(f"load_balance must be a finite number >= 0, got {load_balance}")
        self.temperature_updates, self.trunk_updates = int(temperature_updates), int(trunk_updates)
        self.load_balance = float(load_balance)
        self.trunk_frozen = False
        width = check_positive(width, "width")
        self.top_k = int(top_k)
        self.num_features = int(num_prototypes)
        if hidden:
            layers: list[nn.Module] = []
            for a, b in itertools.pairwise([self.in_dim, *hidden]):
                layers += [nn.Linear(a, b), ACTIVATIONS[activation]()]
            layers.append(nn.Linear(hidden[-1], int(embedding_dim)))
            if bounded:
                layers.append(nn.Tanh())
            self.embedding = nn.Sequential(*layers)
        else:
            embedding_dim = self.in_dim
            self.embedding = nn.Identity()
        self.centers = nn.Parameter(torch.rand(self.num_features, int(embedding_dim)) * 2 - 1)
        self.log_width = nn.Parameter(torch.full((self.num_features,), math.log(width)))

    @property
    def normalized(self):
        return True

    def set_progress(self, updates: int) -> None:
        """T_k = T (T_end / T)^min(k / K, 1); the trunk frozen once k >= ``trunk_updates`` > 0."""
        fraction = min(updates / self.temperature_updates, 1.0)
        self.temperature = (
            self.temperature_start * (self.temperature_end / self.temperature_start) ** fraction
        )
        self.trunk_frozen = 0 < self.trunk_updates <= updates

    def balance_loss(self, weights: torch.Tensor) -> torch.Tensor:
        """lambda (N sum_i wbar_i^2 - 1), wbar_i = mean_b w_i(x_b): >= 0, 0 at uniform use."""
        mean = weights.reshape(-1, weights.shape[-1]).mean(0)
        return self.load_balance * (self.num_features * mean.pow(2).sum() - 1)

    def forward(self, x):
        """With ``top_k``, the k kept logits are recomputed from their centres, so the backward pass
        touches [..., k] entries, not [..., N]."""
        e = self.embedding(self._check_input(x))
        precision = torch.exp(-2 * self.log_width.clamp(math.log(1e-3), math.log(1e3)))
        if not self.top_k:
            return torch.softmax(self._logits(e, precision), -1)
        with torch.no_grad():
            logits = self._logits(e, precision)
            index = logits.topk(self.top_k, -1, sorted=False).indices
        distance = (e.unsqueeze(-2) - self.centers[index]).pow(2).sum(-1)
        kept = -0.5 * distance * precision[index] / self.temperature
        return torch.zeros_like(logits).scatter(-1, index, torch.softmax(kept, -1))

    def _logits(self, e: torch.Tensor, precision: torch.Tensor) -> torch.Tensor:
        """-||e - c_i||^2 / (2 s_i^2 T), with ||e - c||^2 = ||e||^2 + ||c||^2 - 2 e.c (one matmul)."""
        distance = e.pow(2).sum(-1, keepdim=True) + self.centers.pow(2).sum(-1) - 2 * e @ self.centers.t()
        return -0.5 * distance.clamp_min(0) * precision / self.temperature
