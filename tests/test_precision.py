"""``train.precision=bf16``: each network learner's update under ``torch.autocast`` against the same
update in float32 (gradients, losses), the linear head kept in float32, a short run end to end, and
the refusals (a non-network learner, a CPU without bfloat16 units, an unknown value).

The bfloat16 path is exercised on any CPU (``has_native_bf16`` is patched where the machine lacks
bfloat16 units: emulated, the tiny networks here stay fast); only the speed needs the hardware."""

from __future__ import annotations

import pytest
import torch

from rltorch.algorithms import base
from rltorch.approximators.features import OneHot
from rltorch.approximators.heads import LinearHead
from rltorch.errors import ConfigError
from rltorch.training import compose_config, train
from rltorch.training.parts import build_parts

QUIET = ["logger=quiet", "experiment=smoke"]
NETWORK_LEARNERS = [
    ("algo=approx_q", "approximator=mlp"),
    ("algo=actor_critic_replay", "env=gym_pendulum", "approximator=mlp", "actor=mlp"),
    ("algo=actor_critic_replay", "env=gym_pendulum", "approximator=mlp", "actor=mlp", "algo.loss=td3"),
    ("algo=sac", "env=gym_pendulum"),
]


@pytest.fixture
def bf16_units(monkeypatch):
    monkeypatch.setattr(base, "has_native_bf16", lambda device: True)


def replayed_batch(overrides, precision: str, kernels: str = "foreach"):
    """The learner of ``overrides`` (built from seed 0) and one prepared minibatch of random-action
    transitions (env seed 0): the same for both precisions and both optimizer kernels."""
    cfg = compose_config(
        [*QUIET, *overrides, f"train.precision={precision}", f"train.optimizer_kernels={kernels}"]
    )
    torch.manual_seed(0)
    parts = build_parts(cfg, env_seed=0)
    algorithm = parts.algorithm
    torch.manual_seed(0)
    algorithm.replay_buffer.extend(parts.env.rollout(64, break_when_any_done=False).reshape(-1))
    torch.manual_seed(1)
    return algorithm, algorithm.prepare(algorithm.replay_buffer.sample())


def cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a.flatten(), b.flatten(), dim=0))


@pytest.mark.parametrize("overrides", NETWORK_LEARNERS, ids=lambda o: " ".join(o))
def test_a_bf16_update_computes_the_float32_gradients_to_bfloat16_precision(bf16_units, overrides):
    full, batch = replayed_batch(overrides, "fp32")
    mixed, mixed_batch = replayed_batch(overrides, "bf16")
    for a, b in zip(full.parameters(), mixed.parameters(), strict=True):
        assert torch.equal(a, b)
    torch.manual_seed(2)
    with full.update_precision():
        full_stats = full.update(batch)
    torch.manual_seed(2)
    with mixed.update_precision():
        mixed_stats = mixed.update(mixed_batch)

    compared = 0
    for (name, a), b in zip(full.named_parameters(), mixed.parameters(), strict=True):
        assert b.dtype == torch.float32, name  # weights (and so Adam's moments) stay float32
        if a.grad is None or a.grad.abs().max() == 0:
            continue
        assert b.grad.dtype == torch.float32, name
        if a.grad.numel() >= 64:  # a tensor's gradient direction: bfloat16 keeps 8 bits of mantissa
            assert cosine(a.grad, b.grad) > 0.98, name
            compared += 1
    assert compared >= 2
    for key, value in full_stats.items():
        if value.dtype.is_floating_point and value.numel() == 1 and abs(float(value)) > 1e-3:
            assert mixed_stats[key].dtype == torch.float32, key
            assert float(mixed_stats[key]) == pytest.approx(float(value), rel=0.05), key
    with full.update_precision():
        assert not torch.is_autocast_enabled("cpu")
    with mixed.update_precision():
        assert torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16


@pytest.mark.parametrize("overrides", NETWORK_LEARNERS, ids=lambda o: " ".join(o))
def test_fused_optimizer_steps_follow_the_foreach_steps_to_round_off(overrides):
    foreach, batch = replayed_batch(overrides, "fp32", "foreach")
    fused, _ = replayed_batch(overrides, "fp32", "fused")
    for optimizer in fused.optimizers().values():
        for inner in getattr(optimizer, "optimizers", [optimizer]):
            assert inner.defaults["fused"] and not inner.defaults["foreach"]
    for algorithm in (foreach, fused):
        torch.manual_seed(2)
        for _ in range(20):
            algorithm.update(batch)
    moved = 0
    for (name, a), b in zip(foreach.named_parameters(), fused.parameters(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5, msg=name)
        moved += int(not torch.equal(a, b))
    assert moved >= 1  # another kernel (Adam's terms in another order), not the same one


def test_an_unknown_optimizer_kernel_is_refused_listing_the_choices(tmp_path):
    cfg = compose_config([*QUIET, "train.optimizer_kernels=triton"])
    with pytest.raises(
        ConfigError, match=r"train.optimizer_kernels='triton' is not one of \['foreach', 'fused'\]"
    ):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_the_linear_head_keeps_float32_under_autocast():
    head = LinearHead(OneHot(16), 1)
    with torch.no_grad():
        head.theta.normal_(0.0, 5.0)
    phi = torch.randn(32, 16)
    exact = head.head(phi)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed = head.head(phi)
        rounded = head.head(phi.to(torch.bfloat16))
    assert mixed.dtype == torch.float32 and torch.equal(mixed, exact)
    assert rounded.dtype == torch.float32
    assert torch.equal(rounded, head.head(phi.to(torch.bfloat16).float()))


def test_a_short_bf16_run_trains_and_evaluates_end_to_end(bf16_units, tmp_path):
    cfg = compose_config([*QUIET, "approximator=mlp", "train.precision=bf16", "train.total_steps=512"])
    summary = train(cfg, tmp_path / "run")
    assert summary["env_steps"] == 512 and summary["updates"] > 0 and not summary["diverged"]
    assert torch.isfinite(torch.tensor(summary["eval"]["return_mean"]))


@pytest.mark.parametrize("overrides", [("algo=nac",), ("experiment=pendulum_fuzzy_q_iteration",)])
def test_a_learner_without_networks_refuses_bf16_naming_the_ones_that_take_it(
    bf16_units, tmp_path, overrides
):
    cfg = compose_config(["logger=quiet", *overrides, "train.precision=bf16"])
    with pytest.raises(
        ConfigError, match=r"train.precision=bf16 is for the network learners \(.*sac"
    ) as error:
        train(cfg, tmp_path / "run")
    assert "\n" not in str(error.value)
    assert not (tmp_path / "run").exists()


def test_a_cpu_without_bfloat16_units_is_refused(monkeypatch, tmp_path):
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    cfg = compose_config([*QUIET, "algo=sac", "env=gym_pendulum", "train.precision=bf16"])
    with pytest.raises(
        ConfigError, match=r"train.precision=bf16 needs bfloat16 matrix units.*train.precision=fp32"
    ):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_an_unknown_precision_is_refused_listing_the_choices(tmp_path):
    cfg = compose_config([*QUIET, "train.precision=fp16"])
    with pytest.raises(ConfigError, match=r"train.precision='fp16' is not one of \['fp32', 'bf16'\]"):
        train(cfg, tmp_path / "run")
