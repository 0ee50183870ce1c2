"""The notebooks in notebooks/ run top to bottom: a change that breaks an example
breaks the test suite.

Each notebook is executed with nbclient in a fresh python3 kernel, in a temporary working
directory, with its figures sent to a temporary folder ($COIN_JAX_FIGURES); any cell error fails
the test, and each notebook asserts its headline results as data (e.g. the default method
reaches the multistart optimum on every target). Each runs in about 0.5-1.5 min on a 2-core
CPU (marked slow: `python -m pytest -m slow`); CELL_TIMEOUT_S only guards against a hang. Needs
the `test` extra's nbclient, nbformat and ipykernel.
"""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(p.name for p in NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))
EXPECTED = ["01_planar_coin.ipynb", "02_convexity_audit.ipynb", "03_spatial_knot.ipynb",
            "04_adaptive_manipulation.ipynb", "05_scale.ipynb", "06_mobile_tipover.ipynb"]
NEEDS_ROBOTS = {"06_mobile_tipover.ipynb"}  # example-robot-data (the `robots` extra)
CELL_TIMEOUT_S = 600

import nbformat  # noqa: E402  (the `test` extra)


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


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.robots) if n in NEEDS_ROBOTS
                                  else n for n in NOTEBOOKS])
def test_notebook_runs(name, tmp_path, monkeypatch, request):
    import nbclient
    if name in NEEDS_ROBOTS:  # skips (or fails under CI) where the robot data is missing
        request.getfixturevalue("example_robot")("tiago_pro")
    figures = tmp_path / "figures"
    monkeypatch.setenv("COIN_JAX_FIGURES", str(figures))
    # the repository's examples/ (robot files): the kernel runs in tmp_path, and an installed
    # (not editable) coin_jax lies far from the checkout
    monkeypatch.setenv("COIN_JAX_EXAMPLES", str(NOTEBOOK_DIR.parent / "examples"))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, naming the cell, on any error (asserts too)
    assert sorted(figures.glob("*.png")), f"{name}: wrote no figure to $COIN_JAX_FIGURES"
