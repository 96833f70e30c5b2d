"""An env that fails on cue, for the tests of what a failing env or collector worker produces
(``tests/test_workers.py``): a module of its own, so that a collector worker process (started by
``spawn``) imports it by name."""

from __future__ import annotations

import torch
from torchrl.envs import Transform

from rltorch.envs.build import build_env


class Fault(Transform):
    """At the env's ``at``-th step (one step of all copies): a NaN in copy ``copy``'s observation
    (``kind="nan"``), or a RuntimeError raised from inside ``env.step`` (``kind="raise"``), as a
    simulator that became unstable does."""

    def __init__(self, at: int, copy: int = 0, kind: str = "nan"):
        super().__init__()
        self.at, self.copy, self.kind, self.steps = at, copy, kind, 0

    def _step(self, tensordict, next_tensordict):
        self.steps += 1
        if self.steps == self.at:
            if self.kind == "raise":
                raise RuntimeError(f"the simulation became unstable at step {self.at}")
            observation = next_tensordict.get("observation").clone()
            observation[self.copy] = torch.nan
            next_tensordict.set("observation", observation)
        return next_tensordict


def faulty_build_env(cfg_env, *, fault: dict, **kwargs):
    """``build_env`` with a :class:`Fault` of ``fault``'s arguments appended."""
    env = build_env(cfg_env, **kwargs)
    env.append_transform(Fault(**fault))
    return env
