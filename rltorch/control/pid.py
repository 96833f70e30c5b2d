"""A batched discrete PID controller with derivative on measurement and clamping anti-windup.

For a reference r_k and a measurement y_k (one step every ``dt`` seconds), e_k = r_k - y_k and

    I_k = I_{k-1} + e_k dt                      (backward-rectangle integral of the error)
    D_k = (y_k - y_{k-1}) / dt                  (derivative of the *measurement*; D_0 = 0)
    v_k = Kp e_k + Ki I_k - Kd D_k
    u_k = clip(v_k, low, high)

The derivative acts on the measurement, not on the error: for a constant reference both are
equal up to sign, but a step in the reference changes e_k without changing y_k, so it gives no
derivative kick (a jump of Kd * step / dt in u). The first step after a reset has no previous
measurement and takes D_0 = 0.

Anti-windup (``anti_windup="clamping"``, the default) is conditional integration: the step
I_k = I_{k-1} + e_k dt is skipped (I_k = I_{k-1}, and v_k is recomputed with it) when the
output with the new integral would saturate and the error pushes further into that limit,
i.e. v_k > high with e_k > 0, or v_k < low with e_k < 0 (Ki >= 0, so Ki e_k has the sign of
e_k). The integral therefore stops growing while the output is saturated in the direction of
the error and resumes as soon as the error changes sign or the output leaves the limit.
``anti_windup="none"`` always integrates (the classic windup, for comparison).

The controller is batched over env copies: its state is ``integral`` and ``prev_measurement``
[*batch_size, dim] and ``initialized`` [*batch_size] (bool), registered buffers, so they are in
``state_dict()`` and a checkpointed controller resumes exactly; ``reset(mask)`` restarts the
masked copies. Gains and limits are numbers or ``dim`` numbers (one per channel).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from rltorch.errors import ConfigError, check_choice, check_positive

__all__ = ["PID"]

_ANTI_WINDUP = ("clamping", "none")


def _as_channels(value, name: str, dim: int, *, allow_inf: bool = False) -> torch.Tensor:
    """A number or ``dim`` numbers -> float64 tensor [dim]."""
    try:
        out = torch.as_tensor(value, dtype=torch.float64).flatten()
    except (TypeError, ValueError, RuntimeError):
        raise ConfigError(f"{name} must be a number or {dim} numbers, got {value!r}") from None
    if out.numel() == 1:
        out = out.expand(dim).clone()
    if out.numel() != dim:
        raise ConfigError(f"{name} must be a number or {dim} numbers (dim={dim}), got {value!r}")
    if out.isnan().any() or (not allow_inf and not torch.isfinite(out).all()):
        raise ConfigError(f"{name} must be finite numbers, got {value!r}")
    return out


class PID(nn.Module):
    """u = clip(Kp e + Ki integral(e) - Kd dy/dt, low, high), e = reference - measurement.

    Args:
        kp, ki, kd: gains >= 0 (a number, or ``dim`` numbers).
        dt: the sample time in seconds, > 0.
        low, high: output limits, low < high per channel (default unbounded).
        batch_size: the shape of the batch of independent copies (env copies), e.g. ``(16,)``.
        dim: channels per copy; ``forward`` takes measurements of shape [*batch_size, dim].
        anti_windup: ``"clamping"`` (conditional integration, see the module docstring) or ``"none"``.
    """

    integral: torch.Tensor
    prev_measurement: torch.Tensor
    initialized: torch.Tensor

    def __init__(
        self,
        kp=1.0,
        ki=0.0,
        kd=0.0,
        *,
        dt: float,
        low=-math.inf,
        high=math.inf,
        batch_size=(),
        dim: int = 1,
        anti_windup: str = "clamping",
        dtype=torch.float32,
        device="cpu",
    ):
        super().__init__()
        if isinstance(dim, bool) or int(dim) != dim or dim < 1:
            raise ConfigError(f"dim must be an integer >= 1, got {dim!r}")
        dim = int(dim)
        if isinstance(batch_size, int) and not isinstance(batch_size, bool):
            batch_size = (batch_size,)
        try:
            shape = torch.Size(int(d) for d in batch_size)
        except (TypeError, ValueError):
            raise ConfigError(
                f"batch_size must be an int or a shape of ints >= 1, got {batch_size!r}"
            ) from None
        if any(d < 1 for d in shape):
            raise ConfigError(f"batch_size must be an int or a shape of ints >= 1, got {batch_size!r}")
        if dtype not in (torch.float32, torch.float64):
            raise ConfigError(f"dtype={dtype!r} is not one of [torch.float32, torch.float64]")
        self.dt = check_positive(dt, "dt")
        if not math.isfinite(self.dt):
            raise ConfigError(f"dt must be a finite number > 0, got {dt!r}")
        self.anti_windup = check_choice(anti_windup, "anti_windup", _ANTI_WINDUP)
        self.batch_size = shape
        self.dim = dim
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            gain = _as_channels(value, name, dim)
            if (gain < 0).any():
                raise ConfigError(f"{name} must be >= 0, got {value!r}")
            self.register_buffer(name, gain.to(dtype=dtype, device=device), persistent=False)
        low_t = _as_channels(low, "low", dim, allow_inf=True)
        high_t = _as_channels(high, "high", dim, allow_inf=True)
        if not (low_t < high_t).all():
            raise ConfigError(f"output limits must satisfy low < high, got low={low!r}, high={high!r}")
        self.register_buffer("low", low_t.to(dtype=dtype, device=device), persistent=False)
        self.register_buffer("high", high_t.to(dtype=dtype, device=device), persistent=False)
        self.register_buffer("integral", torch.zeros((*shape, dim), dtype=dtype, device=device))
        self.register_buffer("prev_measurement", torch.zeros((*shape, dim), dtype=dtype, device=device))
        self.register_buffer("initialized", torch.zeros(shape, dtype=torch.bool, device=device))

    def extra_repr(self) -> str:
        return (
            f"dt={self.dt}, batch_size={tuple(self.batch_size)}, dim={self.dim}, "
            f"anti_windup={self.anti_windup!r}"
        )

    def forward(self, reference: torch.Tensor, measurement: torch.Tensor) -> torch.Tensor:
        """One control step: (reference broadcastable to [*batch, dim], measurement [*batch, dim]) -> u."""
        y = torch.as_tensor(measurement, dtype=self.integral.dtype, device=self.integral.device)
        if y.shape != self.integral.shape:
            raise ConfigError(
                f"measurement must have shape {tuple(self.integral.shape)} ([*batch_size, dim]), "
                f"got {tuple(y.shape)}"
            )
        r = torch.as_tensor(reference, dtype=y.dtype, device=y.device)
        try:
            r = r.expand_as(y)
        except RuntimeError:
            raise ConfigError(
                f"reference must broadcast to {tuple(y.shape)}, got shape {tuple(r.shape)}"
            ) from None
        error = r - y
        started = self.initialized.unsqueeze(-1)
        derivative = torch.where(started, (y - self.prev_measurement) / self.dt, torch.zeros_like(y))
        integral = self.integral + error * self.dt
        output = self.kp * error + self.ki * integral - self.kd * derivative
        if self.anti_windup == "clamping":
            winding = ((output > self.high) & (error > 0)) | ((output < self.low) & (error < 0))
            integral = torch.where(winding, self.integral, integral)
            output = self.kp * error + self.ki * integral - self.kd * derivative
        with torch.no_grad():
            self.integral.copy_(integral)
            self.prev_measurement.copy_(y)
            self.initialized.fill_(True)
        return torch.maximum(torch.minimum(output, self.high), self.low)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Restarts all copies, or those where ``mask`` ([*batch_size] or [*batch_size, 1] bool) is True."""
        if mask is None:
            keep = torch.zeros(self.batch_size, dtype=torch.bool, device=self.integral.device)
        else:
            mask = torch.as_tensor(mask, device=self.integral.device)
            if mask.dtype != torch.bool:
                raise ConfigError(f"mask must be a bool tensor, got dtype {mask.dtype}")
            if mask.shape == (*self.batch_size, 1):
                mask = mask.squeeze(-1)
            if mask.shape != self.batch_size:
                raise ConfigError(
                    f"mask must have shape {tuple(self.batch_size)} or {(*self.batch_size, 1)}, "
                    f"got {tuple(mask.shape)}"
                )
            keep = ~mask
        with torch.no_grad():
            self.integral.masked_fill_(~keep.unsqueeze(-1), 0.0)
            self.prev_measurement.masked_fill_(~keep.unsqueeze(-1), 0.0)
            self.initialized.logical_and_(keep)
