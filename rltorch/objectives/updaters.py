"""Target-network updates: TorchRL's ``SoftUpdate`` with one fused lerp.

theta^- <- (1 - tau) theta^- + tau theta (Polyak averaging) after every update. TorchRL's
``SoftUpdate.step`` walks the source and target tensordicts parameter by parameter (about 1 ms per
step for the replay actor-critic's four small networks on this CPU, as much as a critic step);
:class:`ForeachSoftUpdate` reads the same (source, target) pairs once and applies one
``torch._foreach_lerp_`` per step (both privates through :mod:`rltorch.compat`).
"""

from __future__ import annotations

from torchrl.objectives import SoftUpdate

from rltorch.compat import foreach_lerp_, soft_update_pairs


class ForeachSoftUpdate(SoftUpdate):
    """``SoftUpdate`` (same constructor, same targets, same ``init_``) with a fused ``step``."""

    def step(self) -> None:
        pairs = self.__dict__.get("_foreach_pairs")
        if pairs is None:
            if not self.initialized:
                return super().step()  # TorchRL's message: call init_() first
            sources, targets = [], []
            source_params, target_params = soft_update_pairs(self)
            for key, source in source_params.items(True, True):
                key = key if isinstance(key, tuple) else (key,)
                target = target_params.get(("target_" + key[0], *key[1:]))
                if target.requires_grad:
                    raise RuntimeError("the target parameter is part of a graph.")
                sources.append(source.data)
                targets.append(target.data)
            pairs = self.__dict__["_foreach_pairs"] = (sources, targets)
        foreach_lerp_(pairs[1], pairs[0], 1.0 - self.eps)
