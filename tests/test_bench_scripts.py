"""Scripts in bench/ that the docs tell people to run: they run, and measure what they say."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def skip_without_git():
    """The scripts that compare against a commit need this checkout's history."""
    if subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True).returncode:
        pytest.skip("not a git checkout")


@pytest.fixture(scope="module")
def turntable4_table(tmp_path_factory):
    """A tiny saved ray table of turntable4 (seconds to train), shared by the spatial scripts."""
    from coin_jax import spatial
    path = tmp_path_factory.mktemp("tables") / "t4.npz"
    spatial.train(spatial.spatial_presets()["turntable4"], n_samples=8, n_seeds=8,
                  directions=spatial.sphere_directions(3, 4)).save(path)
    return path


@pytest.mark.slow
def test_paired_ab_against_head_finds_the_same_answers(planar4_table, tmp_path):
    """Against HEAD (the working tree's own code, in a fresh clone) the two sides must give
    the same answers exactly, and the script prints a ratio per side; a bad REF is a one-line
    error and a non-zero exit."""
    skip_without_git()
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
    first_calls = subprocess.run(script + ["HEAD", "--kind", "planar", "--table", str(table),
                                           "--targets", "4", "--pairs", "1", "--compile"],
                                 capture_output=True, text=True, timeout=600)
    assert first_calls.returncode == 0, first_calls.stderr
    assert "1 pairs of first calls" in first_calls.stdout
    assert "s per first call" in first_calls.stdout
    bad = subprocess.run(script + ["no-such-ref", "--kind", "planar", "--table", str(table)],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "REF: git archive 'no-such-ref' failed" in bad.stderr


@pytest.mark.slow
def test_paired_ab_tracks_the_knot_with_both_sides(turntable4_table):
    """`--kind knot`: both sides track the same knot in keyed mode; against HEAD the answers
    are the same exactly, and the figures are per waypoint."""
    skip_without_git()
    run = subprocess.run([sys.executable, str(REPO / "bench" / "paired_ab.py"), "HEAD", "--kind",
                          "knot", "--table", str(turntable4_table), "--targets", "24",
                          "--pairs", "2"], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    assert "us/waypoint" in run.stdout and "new / old per pair: median" in run.stdout
    assert "statuses equal 1.0000, iterations equal 1.0000" in run.stdout
    assert "max |d eta| where both converged 0.00e+00" in run.stdout


@pytest.mark.slow
def test_spatial_step_profile_times_every_stage_of_both_trees(turntable4_table):
    """bench/spatial_step_profile.py reaches the solver's private stages (`_init`, `_step`,
    `_finish`, `_inertia`), so a change of their signatures must not leave it broken: it
    prints a time for every stage of the base, this tree and the step without the shift."""
    skip_without_git()
    run = subprocess.run([sys.executable, str(REPO / "bench" / "spatial_step_profile.py"),
                          "--base", "HEAD", "--robot", "turntable4", "--targets", "8",
                          "--repeats", "1", "--table", str(turntable4_table)],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    rows = {tuple(line.split()[:-4]) for line in run.stdout.splitlines() if "us/lane" in line}
    stages = {("derivatives",), ("finish",), ("init",), ("step",), ("step,", "one", "vmap")}
    assert rows == {(*s, *who) for s in stages for who in (("base",), ("this", "tree"))} | {
        ("step", "no", "shift")}


@pytest.mark.slow
def test_keyed_tracking_script_grades_every_mode_against_coin(turntable4_table):
    """bench/keyed_tracking.py runs on a small table and prints one row per mode and stride,
    coin mode graded against itself (nothing above or below its own eta)."""
    run = subprocess.run([sys.executable, str(REPO / "bench" / "keyed_tracking.py"), "--table",
                          str(turntable4_table), "--points", "24", "--strides", "4,8",
                          "--repeats", "1"], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    rows = {line.split("|")[1].strip(): line.split("|")[2:-1] for line in run.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| mode")}
    assert set(rows) == {"coin", "continuation", "keyed, stride 4", "keyed, stride 8"}
    assert [int(x) for x in rows["coin"][2:4]] == [0, 0]
    assert all(float(r[0]) > 0 for r in rows.values())


@pytest.mark.slow
def test_top_map_script_rebuilds_the_tables_own_map(turntable4_table, tmp_path):
    """bench/top_map.py learns the map of the default size, grid and growth exactly as
    training did (the table's own map), and grades every configuration it is given; an atlas
    table is a one-line error."""
    script = [sys.executable, str(REPO / "bench" / "top_map.py")]
    run = subprocess.run(script + ["--table", str(turntable4_table), "--map-targets", "500",
                                   "10000", "--cells", "18x24", "9x12", "--held-out", "300"],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    assert "the table's own map equals the row of 10000 targets and 18x24 cells: yes" \
        in run.stdout
    rows = [line.split("|")[1:-1] for line in run.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| map")]
    assert [(int(r[0]), r[2].strip()) for r in rows] == [
        (500, "18x24"), (500, "9x12"), (10000, "18x24"), (10000, "9x12")]
    default = rows[2]  # the table's own map: it skips some over-the-top lanes, not all
    before, after = (float(x) for x in default[7].split("->"))
    assert 0 < float(default[6].strip(" %")) < 100 and after < before
    from coin_jax import spatial
    atlas = tmp_path / "atlas.npz"
    spatial.train(spatial.spatial_presets()["turntable4"], kind="atlas", n_samples=16,
                  n_seeds=4).save(atlas)
    bad = subprocess.run(script + ["--table", str(atlas)], capture_output=True, text=True,
                         timeout=600)
    assert bad.returncode == 2 and "is an atlas" in bad.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_warm_barrier_script_grades_each_initial_barrier(tmp_path):
    """bench/warm_barrier.py prints one row per initial barrier, and each barrier reaches the
    solver; an unknown arm, a table of another floor or arm and a bad --mu0 are one-line
    errors."""
    from coin_jax import spatial
    table = tmp_path / "t4_floor.npz"
    spatial.train(spatial.spatial_presets()["turntable4"], kind="atlas", n_samples=16,
                  n_seeds=4, floor=-0.25).save(table)
    script = [sys.executable, str(REPO / "bench" / "warm_barrier.py"), "--table", str(table)]
    run = subprocess.run(script + ["--arm", "turntable4", "--floor", "-0.25", "--targets", "12",
                                   "--seeds", "8", "--mu0", "1e-2,1e-6", "--repeats", "1"],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    rows = [line.split("|")[1:-1] for line in run.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| mu0")]
    assert [float(r[0]) for r in rows] == [1e-2, 1e-6]
    for r in rows:
        assert 0 <= float(r[1].strip(" %")) <= 100 and float(r[3].split("/")[0]) > 0
    # the barrier reaches the solver: above the floor it changes the iterations
    assert rows[0][3] != rows[1][3]
    for bad, message in ((["--arm", "nosuch"], "--arm: expected"),
                         (["--arm", "turntable4"], "was trained with floor -0.25"),
                         (["--arm", "spatial11", "--floor", "-0.25"], "--table:"),
                         (["--arm", "turntable4", "--floor", "-0.25", "--mu0", "x"], "--mu0:")):
        failed = subprocess.run(script + bad, capture_output=True, text=True, timeout=600)
        assert failed.returncode == 2 and message in failed.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_training_seeds_script_counts_the_seeds_reaching_the_multistart_optimum(tmp_path):
    """bench/training_seeds.py: every kept sample's best is the multistart's answer with the
    same seeds (`multistart_solve`, another code path), at least one and at most all seeds
    reach it, and the printed fewest is the fewest; a planar or unknown arm is a one-line
    error and exit 2."""
    import json

    import numpy as np
    from coin_jax import spatial
    out = tmp_path / "seeds.json"
    script = [sys.executable, str(REPO / "bench" / "training_seeds.py")]
    run = subprocess.run(script + ["--arm", "turntable4", "--samples", "6", "--seeds", "16",
                                   "--rays", "3", "4", "--json", str(out)],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    res = json.loads(out.read_text())
    kept, counts = np.array(res["kept"]), np.array(res["seeds_reaching"])
    assert kept.any() and np.all((counts[kept] >= 1) & (counts[kept] <= 16))
    assert f"fewest {counts[kept].min()} " in run.stdout and res["fewest"] == counts[kept].min()
    chain = spatial.spatial_presets()["turntable4"]
    targets = (spatial.coin_centre(chain) + np.array(res["radii"])[None, :, None]
               * np.array(res["directions"])[:, None, :])
    ref = spatial.multistart_solve(chain, targets.reshape(-1, 3), n_seeds=16, seed=0)
    np.testing.assert_allclose(np.array(res["best_eta"])[kept],
                               ref.eta.reshape(kept.shape)[kept], atol=1e-12)
    for bad, message in ((["--arm", "planar4"], "is planar"), (["--arm", "nosuch"], "--arm:")):
        failed = subprocess.run(script + bad, capture_output=True, text=True, timeout=600)
        assert failed.returncode == 2 and message in failed.stderr.strip().splitlines()[-1]
