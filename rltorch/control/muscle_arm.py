"""The classical reference of ``env=muscle_arm``: a joint-space PID on each joint's pressure difference
with a fixed co-contraction, its joint references from the inverse kinematics of the target.

For joint j with reference q*_j = IK(target)_j (:meth:`~rltorch.envs.MuscleArmEnv.inverse_kinematics`),
the :class:`~rltorch.control.PID` (derivative on the measurement, clamping anti-windup) gives the
pressure difference dP_j = PID(q*_j, q_j) in [-max_pressure, max_pressure] bar, and the pair gets

    u_flex = clip(P_c + dP_j / 2, 0, max_pressure),   u_ext = clip(P_c - dP_j / 2, 0, max_pressure),

with P_c = ``co_contraction`` fixed (the stiffness is chosen once, not per target). It reads the physical
``state`` of the env (angles, target), so it acts on the exact model as well as on the env. The default
gains (kp 1 bar / rad, ki 6 bar / (rad s), kd 0.3 bar s / rad, P_c = 2.5 bar on both joints) are the best of
a small grid on 100 targets of seed 7 (not the benchmark's), picked while the joint friction was 0.2 / 0.1
N m s / rad, where larger kp or kd oscillated (the 0.1 s pressure lag sits in the loop). At the env's
friction 0.5 / 0.3 they hold all 100 of seed 7 within 2 cm for 1 s (reach 1.36 s on average); kp 2 or
kd 0.5 hold all 100 too, later (1.69 s, 1.55 s), ki 3 holds 91 % (the gravity sag lasts longer).
"""

from __future__ import annotations

import torch
from torch import nn

from rltorch.control.pid import PID
from rltorch.errors import ConfigError

__all__ = ["MuscleArmPID"]


class MuscleArmPID(nn.Module):
    """state [*batch_size, 11] of ``env=muscle_arm`` -> pressure commands [*batch_size, 4] (bar).

    Args:
        env: the :class:`~rltorch.envs.MuscleArmEnv` (its dt, pressure bound and kinematics).
        kp, ki, kd: gains per joint (bar / rad, bar / (rad s), bar s / rad), a number or two.
        co_contraction: P_c in [0, max_pressure] bar, the mean pressure of each pair.
        batch_size: the copies controlled at once (each with its own integral).
    """

    def __init__(self, env, *, kp=1.0, ki=6.0, kd=0.3, co_contraction: float = 2.5, batch_size=()):
        super().__init__()
        self.env = env
        if not 0.0 <= float(co_contraction) <= env.max_pressure:
            raise ConfigError(
                f"co_contraction must be in [0, {env.max_pressure}] bar, got {co_contraction!r}"
            )
        self.co_contraction = float(co_contraction)
        self.pid = PID(
            kp,
            ki,
            kd,
            dt=env.dt,
            low=-env.max_pressure,
            high=env.max_pressure,
            batch_size=batch_size,
            dim=2,
            dtype=env.dtype,
        )

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Restarts the integrals (all copies, or those where ``mask`` is True)."""
        self.pid.reset(mask)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        reference = self.env.inverse_kinematics(state[..., 8:10])
        difference = self.pid(reference, state[..., 0:2])
        half = (
            difference.repeat_interleave(2, -1) / 2 * torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=state.dtype)
        )
        return (self.co_contraction + half).clamp(0.0, self.env.max_pressure)
