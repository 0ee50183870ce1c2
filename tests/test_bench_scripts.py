"""Scripts in bench/ that the docs tell people to run: they run, and measure what they say."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_paired_ab_against_head_finds_the_same_answers(planar4_table, tmp_path):
    """Against HEAD (the working tree's own code, in a fresh clone) the two sides must give
    the same answers exactly, and the script prints a ratio per side; a bad REF is a one-line
    error and a non-zero exit."""
    if subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    table = tmp_path / "p4.npz"
    planar4_table.save(table)
    script = [sys.executable, str(REPO / "bench" / "paired_ab.py")]
    run = subprocess.run(script + ["HEAD", "--kind", "planar", "--table", str(table),
                                   "--targets", "4", "--pairs", "2"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "new / old per pair: median" in run.stdout
    assert "statuses equal 1.0000, iterations equal 1.0000" in run.stdout
    assert "max |d eta| where both converged 0.00e+00" in run.stdout
    bad = subprocess.run(script + ["no-such-ref", "--kind", "planar", "--table", str(table)],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "REF: git archive 'no-such-ref' failed" in bad.stderr
