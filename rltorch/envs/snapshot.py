"""Snapshots of what an env holds outside TorchRL's tensordict, so that a checkpointed run resumes
with every copy exactly where it was.

The torch envs keep their physical state in the tensordict (``state``, ``step_count``, ...), which
the collector carries between batches; what they hold themselves is their generator ``rng`` and
module buffers (the cascade's PID integral). :class:`GeneratorEnv` saves and restores both.
"""

from __future__ import annotations

import torch

from rltorch.errors import ConfigError


class GeneratorEnv:
    """Mixin for envs whose own state is ``self.rng`` (a ``torch.Generator``) and their buffers."""

    rng: torch.Generator

    def snapshot(self) -> dict:
        """``{"rng": generator state, "buffers": state_dict()}``: plain tensors, for checkpoints; copies,
        so later steps (the cascade's PID updates its buffers in place) leave the snapshot as it was."""
        buffers = {key: value.clone() for key, value in self.state_dict().items()}
        return {"rng": self.rng.get_state(), "buffers": buffers}

    def load_snapshot(self, snapshot: dict) -> None:
        """Restores what :meth:`snapshot` returned (of an env built with the same config)."""
        try:
            self.rng.set_state(snapshot["rng"])
            self.load_state_dict(snapshot["buffers"])
        except (KeyError, RuntimeError, TypeError) as error:
            raise ConfigError(
                f"env snapshot does not fit {type(self).__name__} ({type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else ''})"
            ) from None
