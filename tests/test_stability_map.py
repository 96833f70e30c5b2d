"""The stability-map benchmark (scripts/bench_stability_map.py): batched updates, bound, divergence."""

import math
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import HardUpdate, SoftUpdate

from rltorch.objectives import ApproxQLoss

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import bench_stability_map as bench  # noqa: E402

PENDULUM_R_MAX = math.pi**2 + 0.1 * 8.0**2 + 0.001 * 2.0**2


def _reference_loss(cell: bench.Cell, seed: int):
    """One network through the library's ApproxQLoss, with torch.optim and TorchRL's target updaters."""
    q = bench.make_q_network(cell.rule, cell.init_scale, seed)
    loss = ApproxQLoss(
        TensorDictModule(q, ["observation"], ["action_value"]),
        gamma=cell.gamma,
        update=cell.rule,
        trunk="standard",
        delay_value=cell.target != "none",
    )
    optimizer = {"sgd": torch.optim.SGD, "adam": torch.optim.Adam}[cell.optimizer](
        loss.parameters(), lr=cell.lr
    )
    updater = {
        "none": None,
        "soft": lambda: SoftUpdate(loss, tau=bench.SOFT_TAU),
        # TorchRL's HardUpdate copies on every (interval + 1)-th step: interval K - 1 copies every K updates.
        "hard": lambda: HardUpdate(loss, value_network_update_interval=bench.HARD_PERIOD - 1),
    }[cell.target]
    return loss, optimizer, updater() if updater else None


def _transitions_of(batch: bench.Transitions, seed_index: int) -> TensorDict:
    obs = bench.PENDULUM.observation_from_state
    size = batch.action.shape[1]
    return TensorDict(
        {
            "observation": obs(batch.state[seed_index]),
            "action": batch.action[seed_index],
            "next": {
                "observation": obs(batch.next_state[seed_index]),
                "reward": batch.reward[seed_index].unsqueeze(-1),
                "terminated": torch.zeros(size, 1, dtype=torch.bool),
                "done": torch.zeros(size, 1, dtype=torch.bool),
            },
        },
        batch_size=[size],
    )


@pytest.mark.parametrize("rule", bench.RULES)
@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_batched_updates_equal_approx_q_loss_on_each_network(rule, optimizer, monkeypatch):
    """Three updates of a 3-member ensemble = three ApproxQLoss + torch.optim steps per network, to 1e-5
    (soft, no and hard targets; the hard copy every 2 updates here so that one happens)."""
    monkeypatch.setattr(bench, "HARD_PERIOD", 2)
    lr = {"sgd": (0.01, 0.1, 0.05), "adam": (1e-3, 1e-2, 1e-4)}[optimizer]
    members = [
        (bench.Cell(rule, optimizer, lr[0], "soft", 1.0, 0.99), 0),
        (bench.Cell(rule, optimizer, lr[1], "none", 0.01, 0.9), 1),
        (bench.Cell(rule, optimizer, lr[2], "hard", 1.0, 0.999), 1),
    ]
    seeds = (0, 1)
    ensemble = bench.QEnsemble(members, seeds)
    replay = bench.UniformReplay(seeds)
    references = [_reference_loss(cell, seed) for cell, seed in members]
    for _ in range(3):
        batch = replay.sample()
        ensemble.update(batch)
        for (_, seed), (loss, opt, updater) in zip(members, references):
            opt.zero_grad()
            loss(_transitions_of(batch, seeds.index(seed)))["loss_q"].backward()
            opt.step()
            if updater is not None:
                updater.step()
    for i, (loss, _, _) in enumerate(references):
        for name, param in loss.named_parameters():
            batched = ensemble.params["q." + name.removeprefix("value_network_params.module.")][i]
            torch.testing.assert_close(batched, param.detach(), atol=1e-5, rtol=1e-5)


def _max_theta_trace(members, seeds, updates):
    ensemble = bench.QEnsemble(members, seeds)
    replay = bench.UniformReplay(seeds)
    initial = ensemble.params["q.theta"].abs().amax((1, 2))
    peaks = initial.clone()
    for _ in range(updates):
        ensemble.update(replay.sample())
        peaks = torch.maximum(peaks, ensemble.params["q.theta"].abs().amax((1, 2)))
    return ensemble, initial, peaks


def test_averaging_with_sgd_stays_within_its_bound_where_standard_leaves_it():
    """max|theta_k| <= max(max|theta_0|, r_max / (1 - gamma)) at every update for averaging + SGD (lr <= 1);
    the standard network with the same settings and data goes past that bound."""
    cells = [
        bench.Cell("averaging", "sgd", lr, target, scale, gamma)
        for lr, target, scale, gamma in [
            (0.1, "none", 1000.0, 0.9),
            (0.1, "soft", 1000.0, 0.99),
            (1.0, "none", 1000.0, 0.9),
            (1.0, "hard", 0.01, 0.9),
        ]
    ]
    seeds = (0, 1)
    members = [(cell, seed) for cell in cells for seed in seeds]
    ensemble, initial, peaks = _max_theta_trace(members, seeds, 200)
    gamma = torch.tensor([cell.gamma for cell, _ in members])
    bound = torch.maximum(initial, PENDULUM_R_MAX / (1 - gamma))
    assert bool(ensemble.active.all())
    assert bool((peaks <= bound * (1 + 1e-6)).all()), (peaks, bound)

    standard = [(bench.Cell("standard", "sgd", 0.01, "none", 1000.0, 0.9), seed) for seed in seeds]
    _, initial, peaks = _max_theta_trace(standard, seeds, 200)
    assert bool((peaks > 1.15 * torch.maximum(initial, torch.tensor(PENDULUM_R_MAX / 0.1))).all())


def test_standard_network_diverges_with_sgd_lr_one_and_averaging_does_not():
    """SGD lr = 1 from theta_0 ~ U[-1000, 1000]: every standard network diverges; no averaging one does."""
    seeds = (0, 1, 2)
    members = [(bench.Cell(rule, "sgd", 1.0, "none", 1000.0, 0.99), s) for rule in bench.RULES for s in seeds]
    runs = bench.run_group(members[:3], seeds, 100) + bench.run_group(members[3:], seeds, 100)
    standard, averaging = runs[:3], runs[3:]
    assert all(r["diverged"] for r in standard)
    assert all(1 <= r["diverged_at"] <= 100 for r in standard)
    assert not any(r["diverged"] for r in averaging)
    assert all(r["theta_peak"] <= max(r["theta_initial"], PENDULUM_R_MAX / 0.01) for r in averaging)
    assert all(math.isfinite(r["return"]) and -200 * PENDULUM_R_MAX <= r["return"] <= 0 for r in averaging)


@pytest.mark.slow
def test_report_has_one_row_per_cell_and_writes_the_heatmaps(tmp_path):
    grid = {
        "learning_rates": {"sgd": (1.0,), "adam": (1e-3,)},
        "targets": ("none", "hard"),
        "init_scales": (1.0,),
        "gammas": (0.9,),
    }
    cells = bench.grid_cells(grid)
    assert len(cells) == 2 * 2 * 2
    runs, seconds = bench.run_grid(cells, (0,), 20, log=lambda *_: None)
    assert len(runs) == len(cells) and set(seconds) == {
        "standard/sgd",
        "standard/adam",
        "averaging/sgd",
        "averaging/adam",
    }
    summaries = bench.summarize(cells, runs)
    table = bench.cell_table(summaries).splitlines()
    rows = [line for line in table[2:] if line.startswith("| ")]
    assert len(rows) == len(cells)
    assert rows[0].startswith("| standard | sgd | 1 | none | 1 | 0.9 | 1/1 |")
    text = bench.report(cells, runs, seconds, 20, (0,), "standard", 1.0, -1300.0)
    assert "- standard: 2/4 runs diverged, in 2/4 cells." in text
    assert "- averaging: 0/4 runs diverged, in 0/4 cells." in text
    paths = bench.heatmaps(summaries, tmp_path)
    assert [p.name for p in paths] == ["divergence.png", "return.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
