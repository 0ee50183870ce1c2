"""The over-the-top map (`spatial.top_map`): learned at training, gating COIN's lanes."""

import dataclasses

import jax
import numpy as np
import pytest

from coin_jax import SolverOptions, Status
from coin_jax import spatial as sp
from coin_jax.spatial import coin, top_map
from coin_jax.spatial.geometry import direction, direction_cell, elevation_azimuth

ETA_TOL = 1e-6       # kg m: the same minimum (as reaches_reference)
SAME_LANE = 1e-9     # kg m: a lane run in a smaller batch, the same iterates to round-off
N_SAMPLES, N_SEEDS = 12, 16  # small training of turntable4, the cheapest preset
lanes = jax.jit(coin.coin_lanes, static_argnames=("options", "n_candidates", "over_the_top",
                                                  "n_neighbours"))


@pytest.fixture(scope="module")
def table():
    return sp.train(sp.spatial_presets()["turntable4"], n_samples=N_SAMPLES, n_seeds=N_SEEDS)


@pytest.fixture(scope="module")
def targets(table):
    """Random targets over the training band, from another stream than the map's."""
    return sp.random_targets(table.arm, 512, seed=11)


def test_direction_cell_by_hand():
    shape = (18, 24)  # 10 x 15 degree cells
    for elevation, azimuth, cell in ((-90, -180, (0, 0)), (90, 180, (17, 23)), (0, 0, (9, 12)),
                                     (-5, -1, (8, 11)), (44, 100, (13, 18))):
        assert tuple(int(i) for i in direction_cell(np.radians(elevation), np.radians(azimuth),
                                                    shape)) == cell
    b, g = np.radians([-60.0, 10.0, 80.0]), np.radians([-170.0, 30.0, 120.0])
    np.testing.assert_allclose(np.stack(elevation_azimuth(direction(b, g))), [b, g], atol=1e-12)


def test_grown_marks_the_eight_neighbours_and_wraps_in_azimuth():
    marked = np.zeros((4, 6), bool)
    marked[0, 0] = True
    expected = np.zeros((4, 6), bool)
    expected[np.ix_([0, 1], [5, 0, 1])] = True  # no row above the first; azimuth wraps
    np.testing.assert_array_equal(top_map.grown(marked), expected)


def test_training_learns_a_map_that_skips_most_over_the_top_lanes(table):
    cells = table.top_cells
    assert cells.shape == top_map.CELLS and cells.dtype == bool
    assert 0 < cells.sum() < cells.size / 2
    assert "over the top in" in table.describe()


def test_skipped_lanes_cost_nothing_and_the_others_are_unchanged(table, targets):
    data, _, _, axis, floor = coin.coin_arguments(table, "coin", 2, None, None, None)
    gated = lanes(table.arm, data, table.centre, targets, SolverOptions(), axis, floor=floor)
    always = lanes(table.arm, data, table.centre, targets, SolverOptions(), axis,
                   over_the_top=True, floor=floor)
    tried = table.top_cells[top_map.cells_of(table.centre, targets)]
    assert 0 < tried.mean() < 0.5
    run = np.ones(gated.status.shape, bool)
    run[:, -top_map.top_lanes(table):] = tried[:, None]  # the last lanes: over the top
    status, its = np.asarray(gated.status), np.asarray(gated.iterations)
    assert np.all(status[~run] == Status.NONFINITE) and np.all(its[~run] == 0)
    np.testing.assert_array_equal(status[run], np.asarray(always.status)[run])
    np.testing.assert_array_equal(its[run], np.asarray(always.iterations)[run])
    converged = run & (status == Status.CONVERGED)  # a diverging lane's iterates amplify
    np.testing.assert_allclose(np.asarray(gated.eta)[converged],  # round-off
                               np.asarray(always.eta)[converged], atol=SAME_LANE, rtol=0)


def test_the_map_keeps_every_targets_best(table, targets):
    """Against every lane run (the map's only risk is a skipped lane that would have won)."""
    gated = coin.coin_solve(table, targets)
    always = coin.coin_solve(table, targets, over_the_top=True)
    found = np.asarray(always.status) == Status.CONVERGED
    assert found.mean() > 0.9
    assert np.all(np.asarray(gated.status)[found] == Status.CONVERGED)
    assert np.all(np.asarray(gated.eta)[found] <= np.asarray(always.eta)[found] + ETA_TOL)


def test_map_options_and_files(table, tmp_path):
    arm = table.arm
    with pytest.raises(ValueError, match="map_targets: expected >= 0"):
        sp.train(arm, n_samples=N_SAMPLES, n_seeds=N_SEEDS, map_targets=-1)
    with pytest.raises(ValueError, match="map_targets: only for a table of kind 'rays'"):
        sp.train(arm, kind="atlas", map_targets=100)
    path = tmp_path / "t.npz"
    table.save(path)
    np.testing.assert_array_equal(sp.SpatialTable.load(path).top_cells, table.top_cells)
    # a table without a map (map_targets=0, or saved before maps) tries the turn everywhere
    plain = dataclasses.replace(table, top_cells=None)
    assert np.all(np.asarray(plain.device.top_cells)) and \
        plain.device.top_cells.shape == top_map.CELLS
    assert "over the top everywhere" in plain.describe()
    with pytest.raises(ValueError, match="top_cells: expected a 2-D bool array"):
        dataclasses.replace(table, top_cells=np.ones(5)).check()


def test_the_map_serves_only_what_it_was_learned_for(table):
    """The default candidates about the lateral axis; other settings turn everywhere."""
    def resolved(n_candidates=2, axis=None, over_the_top=None):
        return coin.coin_arguments(table, "coin", n_candidates, axis, over_the_top, None)[2]
    assert resolved() is None and resolved(axis=sp.lateral_axis()) is None
    assert resolved(n_candidates=3) is True
    assert resolved(axis=sp.TippingAxis(np.zeros(3), np.array([1.0, 0.0, 0.0]))) is True
    assert resolved(over_the_top=np.False_) is False  # numpy bools become Python's
    with pytest.raises(ValueError, match="over_the_top: expected None, True or False"):
        resolved(over_the_top="yes")
