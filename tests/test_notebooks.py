"""Every notebook executes top to bottom (outputs are stripped in the repository).

A notebook's first code cell tagged ``parameters`` holds its budgets (papermill's convention);
the test runs every cell with the smaller budgets of :data:`TEST_BUDGETS`, injected right after
that cell, so it checks that the whole notebook works, not the numbers of its full-budget runs
(those are the benchmarks').

The notebooks a test worker runs share one kernel (a kernel's start and the first imports of
torch and the app cost 5-10 s a notebook): before each, ``%reset -f`` empties the namespace (a
notebook that forgot an import still fails), the figures are closed, torch's global defaults
restored and the working directory is the test's own."""

import os
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.notebook

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
TEST_BUDGETS = {
    "01_classical_rl.ipynb": {
        "DIVERGENCE_STEPS": 300,
        "MAZE_GAMMAS": 3,
        "MAZE_ITERATIONS": 300,
        "CLEANING_STEPS": 300,
    },
    "02_pendulum_q_learning.ipynb": {"TOTAL_STEPS": 1500},
    "03_standard_vs_averaging.ipynb": {
        "RUNS": 16,
        "STEPS": 300,
        "GAMMAS": 3,
        "SWEEP_ITERATIONS": 300,
        "GAMMA1_ITERATIONS": 500,
        "DRAWS": 1,
        "CONVERGENCE_ITERATIONS": 500,
    },
    "04_actor_critic.ipynb": {
        "ONLINE_STEPS": 12_800,
        "REPLAY_STEPS": 400,
        "CASCADE_STEPS": 10_240,
        "MODEL_UPDATES": 150,
        "VARIANT_STEPS": 300,
        "VARIANT_EVAL_EVERY": 150,
        "DC_VARIANT_STEPS": 8192,
        "DC_VARIANT_EVAL_EVERY": 4096,
        "VARIANT_EVAL_EPISODES": 2,
    },
    "05_fetch.ipynb": {"TOTAL_STEPS": 400, "EVAL_EVERY": 200, "EVAL_EPISODES": 2},
    "06_space_and_muscle_arm.ipynb": {
        "SPACE_STEPS": 1200,
        "SPACE_EVAL_EVERY": 1200,
        "EVAL_EPISODES": 4,
        "ARM_STEPS": 4096,
        "REPLAY_ARM_STEPS": 2560,
    },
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


FRESH_START = """\
get_ipython().run_line_magic("reset", "-f")
import os as _os, matplotlib.pyplot as _plt, torch as _torch
_plt.close("all")
_torch.set_default_dtype(_torch.float32)
_torch.set_grad_enabled(True)
_os.chdir({directory!r})
del _os, _plt, _torch
"""


@pytest.fixture(scope="module")
def kernel(tmp_path_factory):
    """One python3 kernel for the notebooks this worker runs."""
    from jupyter_client.manager import KernelManager

    manager = KernelManager(kernel_name="python3")
    manager.start_kernel(cwd=str(tmp_path_factory.mktemp("kernel")), env={**os.environ, "MPLBACKEND": "Agg"})
    yield manager
    manager.shutdown_kernel(now=True)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, kernel):
    notebook = nbformat.read(path, as_version=4)
    assert all(not cell.get("outputs") for cell in notebook.cells if cell.cell_type == "code"), (
        "strip outputs"
    )
    with_test_budgets(notebook, TEST_BUDGETS.get(path.name, {}))
    notebook.cells.insert(0, nbformat.v4.new_code_cell(FRESH_START.format(directory=str(tmp_path))))
    NotebookClient(notebook, km=kernel, timeout=300, kernel_name="python3").execute()
    assert all(cell.get("outputs") is not None for cell in notebook.cells if cell.cell_type == "code")
    assert any(cell.get("outputs") for cell in notebook.cells[1:] if cell.cell_type == "code")


def test_test_budgets_name_existing_notebooks():
    assert set(TEST_BUDGETS) <= {p.name for p in NOTEBOOKS}
