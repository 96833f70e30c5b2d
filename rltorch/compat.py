"""Every TorchRL / tensordict / torch private the package touches, in one place.

Each is justified where it is used and checked by ``tests/test_compat.py``, one test per private,
which fails naming it when an upgrade removes or changes it (pinned: torch 2.13, torchrl 0.14.1,
tensordict 0.14.3). Nothing else in ``rltorch`` reads a private attribute of these libraries.

- ``Collector._carrier``: the copies' observations and states between two batches (exact resume:
  ``Collector.state_dict`` leaves it out).
- ``Collector._traj_pool``: the trajectory-id counter (exact resume).
- ``<collector>._weight_sync_schemes``: left running by ``shutdown`` (a process that never ends).
- ``SharedMemWeightSyncScheme._wait_for_ack`` / ``._ack_queues``: overridden and read by
  ``rltorch.training.collectors.WatchedWeightSync`` (TorchRL's wait blocks for ever on a dead worker).
- ``SoftUpdate._sources`` / ``SoftUpdate._targets``: the (source, target) parameter pairs, read
  once for a fused Polyak step.
- ``torch._foreach_lerp_``: that fused step.
- ``TensorDictModule._write_to_tensordict``: overridden by ``TensorModule`` (plain-tensor outputs
  written directly; tensordict 0.14 searches ``sys.path`` for pandas on every forward otherwise).
- ``WandbLogger._log_payload``: one W&B row under the tag's own step metric, for media (images)
  that ``log_metrics`` would coerce to numbers.
"""

from __future__ import annotations


def collector_carrier(collector):
    """The local collector's carrier tensordict (``Collector._carrier``)."""
    return collector._carrier


def collector_traj_pool(collector):
    """The local collector's trajectory-id pool (``Collector._traj_pool``)."""
    return collector._traj_pool


def weight_sync_schemes(collector) -> dict:
    """A collector's weight-sync schemes by name (``_weight_sync_schemes``; empty where it has none)."""
    return getattr(collector, "_weight_sync_schemes", None) or {}


def ack_queues(scheme) -> dict:
    """A ``SharedMemWeightSyncScheme``'s acknowledgement queue of each worker (``_ack_queues``)."""
    return scheme._ack_queues


WAIT_FOR_ACK = "_wait_for_ack"  # overridden by rltorch.training.collectors.WatchedWeightSync


def wandb_log_payload(logger, payload: dict, step: int) -> None:
    """Logs ``payload`` through a ``WandbLogger`` at ``step`` of each tag's step metric (``_log_payload``)."""
    logger._log_payload(payload, step=step)


def soft_update_pairs(updater) -> tuple:
    """A ``SoftUpdate``'s source and target parameter tensordicts (``_sources``, ``_targets``)."""
    return updater._sources, updater._targets


def foreach_lerp_(targets: list, sources: list, weight: float) -> None:
    """targets_i <- targets_i + weight (sources_i - targets_i), in one kernel (``torch._foreach_lerp_``)."""
    import torch

    torch._foreach_lerp_(targets, sources, weight)


TENSORDICT_MODULE_WRITE = "_write_to_tensordict"  # overridden by rltorch.algorithms.networks.TensorModule
