"""The notebooks in notebooks/ run top to bottom (issue 10): a change that breaks an example
breaks the test suite.

Each notebook is executed with nbclient in a fresh python3 kernel, in a temporary working
directory, with its figures sent to a temporary folder ($COIN_JAX_FIGURES); any cell error fails
the test. Budget: each notebook runs in about 0.5-1.5 min on a 2-core CPU (the whole file in
under 6 min); a notebook that takes longer than NOTEBOOK_BUDGET_S fails, so that examples stay
small. Needs the `test` extra's nbclient, nbformat and ipykernel (skipped without them).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(p.name for p in NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))
EXPECTED = ["01_planar_coin.ipynb", "02_convexity_audit.ipynb", "03_spatial_knot.ipynb",
            "04_adaptive_manipulation.ipynb", "05_scale.ipynb"]
CELL_TIMEOUT_S = 300
NOTEBOOK_BUDGET_S = float(os.environ.get("COIN_JAX_NOTEBOOK_BUDGET_S", 240))

nbformat = pytest.importorskip("nbformat")


def test_every_notebook_is_there():
    assert NOTEBOOKS == EXPECTED


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_stored_without_outputs(name):
    """Outputs stay out of git: figures go to files, cells carry no outputs or counts."""
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code), \
        f"{name}: strip the outputs (e.g. jupyter nbconvert --clear-output --inplace)"
    assert sum(c.cell_type == "markdown" for c in nb.cells) >= 3, f"{name}: needs prose"
    first = "\n".join(c.source for c in code[:1])
    assert 'jax.config.update("jax_enable_x64", True)' in first, f"{name}: enable x64 first"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs(name, tmp_path, monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    figures = tmp_path / "figures"
    monkeypatch.setenv("COIN_JAX_FIGURES", str(figures))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    start = time.perf_counter()
    client.execute()  # raises CellExecutionError, naming the cell, on any error
    seconds = time.perf_counter() - start
    assert sorted(figures.glob("*.png")), f"{name}: wrote no figure to $COIN_JAX_FIGURES"
    assert seconds < NOTEBOOK_BUDGET_S, f"{name}: ran {seconds:.0f} s (budget {NOTEBOOK_BUDGET_S:.0f} s)"
