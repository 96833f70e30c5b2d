"""Classical controllers as torch modules: batched over env copies, state in buffers (checkpointable)."""

from __future__ import annotations

from rltorch.control.muscle_arm import MuscleArmPID
from rltorch.control.pid import PID

__all__ = ["PID", "MuscleArmPID"]
