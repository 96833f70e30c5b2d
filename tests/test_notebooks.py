"""Every notebook executes top to bottom (outputs are stripped in the repository).

A notebook's first code cell tagged ``parameters`` holds its budgets (papermill's convention);
the test runs every cell with the smaller budgets of :data:`TEST_BUDGETS`, injected right after
that cell, so it checks that the whole notebook works, not the numbers of its full-budget runs
(those are the benchmarks')."""

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.notebook

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
TEST_BUDGETS = {
    "01_classical_rl.ipynb": {"DIVERGENCE_STEPS": 300, "MAZE_GAMMAS": 3, "CLEANING_STEPS": 300},
    "02_pendulum_q_learning.ipynb": {"TOTAL_STEPS": 1500},
    "03_standard_vs_averaging.ipynb": {
        "RUNS": 16,
        "STEPS": 300,
        "GAMMAS": 3,
        "GAMMA1_ITERATIONS": 500,
        "DRAWS": 1,
        "CONVERGENCE_ITERATIONS": 500,
    },
    "04_actor_critic.ipynb": {
        "ONLINE_STEPS": 25_600,
        "REPLAY_STEPS": 600,
        "CASCADE_STEPS": 10_240,
        "MODEL_UPDATES": 150,
    },
    "05_fetch.ipynb": {"TOTAL_STEPS": 400, "EVAL_EVERY": 200, "EVAL_EPISODES": 2},
}


def with_test_budgets(notebook, budgets: dict) -> None:
    """Inserts ``NAME = value`` lines after the ``parameters`` cell, each name one it assigns."""
    if not budgets:
        return
    (index,) = [i for i, c in enumerate(notebook.cells) if "parameters" in c.metadata.get("tags", [])]
    assigned = set(re.findall(r"^(\w+)\s*=", notebook.cells[index].source, flags=re.M))
    assert set(budgets) <= assigned, (
        f"the parameters cell no longer assigns {sorted(set(budgets) - assigned)}"
    )
    source = "\n".join(f"{name} = {value!r}" for name, value in budgets.items())
    notebook.cells.insert(index + 1, nbformat.v4.new_code_cell(source))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(path, as_version=4)
    assert all(not cell.get("outputs") for cell in notebook.cells if cell.cell_type == "code"), (
        "strip outputs"
    )
    with_test_budgets(notebook, TEST_BUDGETS.get(path.name, {}))
    NotebookClient(
        notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    assert all(cell.get("outputs") is not None for cell in notebook.cells if cell.cell_type == "code")
    assert any(cell.get("outputs") for cell in notebook.cells if cell.cell_type == "code")


def test_test_budgets_name_existing_notebooks():
    assert set(TEST_BUDGETS) <= {p.name for p in NOTEBOOKS}
