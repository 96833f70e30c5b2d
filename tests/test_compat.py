"""One test per TorchRL / tensordict / torch private that rltorch touches (rltorch/compat.py):
each fails naming the private when an upgrade removes or changes it."""

from __future__ import annotations

import inspect

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector

from rltorch import compat


@pytest.fixture(scope="module")
def collector():
    from rltorch.training import compose_config
    from rltorch.training.parts import build_parts

    cfg = compose_config(["experiment=smoke", "env.num_envs=2"])
    parts = build_parts(cfg, env_seed=0)
    collector = Collector(
        parts.env,
        parts.algorithm.acting_policy,
        frames_per_batch=4,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    next(iter(collector))
    yield collector
    collector.shutdown()


def test_collector_carrier_is_the_copies_state_between_batches(collector):
    carrier = compat.collector_carrier(collector)
    assert isinstance(carrier, TensorDictBase), "torchrl Collector._carrier is gone or changed type"
    assert carrier.batch_size == torch.Size([2]) and "observation" in carrier, "Collector._carrier changed"


def test_collector_traj_pool_has_a_state_dict(collector):
    pool = compat.collector_traj_pool(collector)
    state = pool.state_dict()
    pool.load_state_dict(state)
    assert collector.track_traj_ids is not None, "torchrl Collector._traj_pool / track_traj_ids changed"


def test_weight_sync_schemes_are_a_mapping(collector):
    assert hasattr(collector, "_weight_sync_schemes"), "torchrl <collector>._weight_sync_schemes is gone"
    schemes = compat.weight_sync_schemes(collector)
    assert isinstance(schemes, dict)
    assert all(hasattr(scheme, "shutdown") for scheme in schemes.values()), (
        "a weight-sync scheme has no shutdown()"
    )


def test_soft_update_sources_and_targets_pair_up():
    from torchrl.objectives import DQNLoss, SoftUpdate

    loss = DQNLoss(torch.nn.Linear(3, 2), action_space="categorical", delay_value=True)
    updater = SoftUpdate(loss, tau=0.1)
    sources, targets = compat.soft_update_pairs(updater)
    assert isinstance(sources, TensorDictBase) and isinstance(targets, TensorDictBase), (
        "torchrl SoftUpdate._sources / _targets changed"
    )
    for key, _ in sources.items(True, True):
        key = key if isinstance(key, tuple) else (key,)
        assert targets.get(("target_" + key[0], *key[1:]), None) is not None, f"no target for {key}"


def test_foreach_lerp_is_an_in_place_lerp():
    targets, sources = [torch.zeros(3), torch.ones(2)], [torch.ones(3), torch.zeros(2)]
    compat.foreach_lerp_(targets, sources, 0.25)
    assert torch.allclose(targets[0], torch.full((3,), 0.25)) and torch.allclose(
        targets[1], torch.full((2,), 0.75)
    )


def test_tensordict_module_write_has_the_overridden_signature():
    method = getattr(TensorDictModule, compat.TENSORDICT_MODULE_WRITE, None)
    assert method is not None, "tensordict TensorDictModule._write_to_tensordict is gone"
    parameters = list(inspect.signature(method).parameters)
    assert parameters[:5] == ["self", "tensordict", "tensors", "tensordict_out", "out_keys"], (
        f"tensordict TensorDictModule._write_to_tensordict changed its signature: {parameters}"
    )


def test_wandb_logger_log_payload_takes_a_payload_and_a_step():
    from torchrl.record.loggers.wandb import WandbLogger

    method = getattr(WandbLogger, "_log_payload", None)
    assert method is not None, "torchrl WandbLogger._log_payload is gone"
    parameters = inspect.signature(method).parameters
    assert list(parameters)[:2] == ["self", "payload"] and "step" in parameters, (
        f"torchrl WandbLogger._log_payload changed its signature: {list(parameters)}"
    )


def test_shared_mem_weight_sync_waits_for_acks_on_per_worker_queues():
    from torchrl.weight_update import SharedMemWeightSyncScheme

    from rltorch.training.collectors import WatchedWeightSync

    method = getattr(SharedMemWeightSyncScheme, compat.WAIT_FOR_ACK, None)
    assert method is not None, "torchrl SharedMemWeightSyncScheme._wait_for_ack is gone"
    parameters = list(inspect.signature(method).parameters)
    assert parameters == ["self", "worker_ids", "timeout"], (
        f"torchrl SharedMemWeightSyncScheme._wait_for_ack changed its signature: {parameters}"
    )
    assert compat.WAIT_FOR_ACK in vars(WatchedWeightSync)
    assert "_wait_for_ack(" in inspect.getsource(SharedMemWeightSyncScheme.send), (
        "torchrl SharedMemWeightSyncScheme.send no longer waits through _wait_for_ack"
    )
    assert compat.ack_queues(SharedMemWeightSyncScheme()) == {}, (
        "SharedMemWeightSyncScheme._ack_queues changed"
    )
