"""Where the over-the-top turn is needed: a map over target directions, learned at training.

Of a ray table's default warm starts per target (`coin.warm_starts`: the 2 nearest samples,
and the 2 nearest rays turned directly and over the top), the over-the-top pair is a third
of the lanes and about half of the Newton iterations (over the top, the posture is turned
far from where it was trained), yet the best of all six needs it on few targets: 8 of 2,000
random spatial11 targets, 59 of turntable4's, in a few clusters of directions and radii.
Nothing at solve time tells those targets apart (the other four lanes mostly agree on a
worse minimum), so training learns where they are from COIN itself: MAP_TARGETS random
targets over the training band, each solved from its nearest rays turned both ways; the
cells of an elevation x azimuth grid about the COIN centre (`geometry.direction_cell`) where
the pair reached a lower minimum than the same rays turned directly are marked, and grown by
GROW rings of cells. Online, the pair runs only in marked cells. The samples take no part in
the mark, so the extra samples a table learns online (`SpatialTable.with_extra_samples`)
leave its map as valid as it was. Marking where the pair beat every other start instead
(its wins) marks a sparser set: the samples that happen to reach the pair's minimum
hide the cells around it, and spatial11 lost 1 of 2,000 random targets that way.

Measured on the default tables of spatial11 and turntable4 (`python bench/top_map.py`,
docs/spatial.md, "The over-the-top map"): with 10,000 map targets and 10 x 15 degree cells
every one of 40,000 held-out random targets per arm kept the best of its six lanes, the pair
ran on 29-30 % of them, and a target's lanes took 32-36 % fewer Newton iterations; from
5,000 map targets 1-2 of 20,000 spatial11 targets lost it, with 5 x 15 degree cells 0-1.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..core.batching import chunked
from ..core.selection import REFERENCE_TOL
from ..core.solution import SolverOptions, Status
from .coin import CHUNK, DEFAULT_CANDIDATES, coin_lanes
from .geometry import direction_cell, elevation_azimuth, pitch_reach, random_targets
from .newton import floor_array
from .problem import lateral_axis

if TYPE_CHECKING:
    from .training import SpatialTable

CELLS = (18, 24)       # elevation x azimuth cells: 10 x 15 degrees
MAP_TARGETS = 10_000   # random targets the map is learned from (`train_rays`' default)
GROW = 1               # rings of cells added around the marked ones
MAP_STREAM = 7411      # the map's targets draw from their own random stream, apart from the
                       # seeds of bench/ and the tests' target sets


def map_targets(table: SpatialTable, n_targets: int, seed: int = 0) -> np.ndarray:
    """The random targets (n_targets, 3) a map is learned from: over the table's radii
    (`geometry.random_targets`), from the stream MAP_STREAM and `seed`."""
    reach = pitch_reach(table.arm)
    return random_targets(table.arm, n_targets, seed=[MAP_STREAM, seed],
                          band=(table.radii[0] / reach, table.radii[-1] / reach))


def top_lanes(table: SpatialTable) -> int:
    """How many of `coin.warm_starts`' default starts per target are over the top (its last)."""
    return min(DEFAULT_CANDIDATES, len(table.directions))


@jax.jit(static_argnames=("options", "n_top"))
def _top_needed(chain, data, centre, targets, options, axis, floor, n_top):
    """The nearest rays turned directly, then over the top (no samples: they take no part)."""
    lanes = coin_lanes(chain, data, centre, targets, options, axis, over_the_top=True,
                       n_neighbours=0, floor=floor)
    eta = jnp.where(lanes.status == Status.CONVERGED, lanes.eta, jnp.inf)
    return jnp.min(eta[:, n_top:], 1) < jnp.min(eta[:, :n_top], 1) - REFERENCE_TOL


def top_needed(table: SpatialTable, targets, progress: bool = False) -> np.ndarray:
    """Per target (T, 3): the default's nearest rays turned over the top reached a converged
    minimum lower than the same rays turned directly, by more than REFERENCE_TOL (module doc:
    why not lower than every other start's)."""
    data, floor = table.device, floor_array(table.floor)
    return chunked(lambda t: _top_needed(table.arm, data, table.centre, t, SolverOptions(),
                                         lateral_axis(), floor, top_lanes(table)),
                   targets, CHUNK, progress, desc="over-the-top map", fill=np.nan)


def learn_top_cells(table: SpatialTable, n_targets: int = MAP_TARGETS, seed: int = 0,
                    progress: bool = False) -> np.ndarray:
    """The over-the-top map (CELLS, bool) of a ray table (module doc), learned from
    `map_targets(table, n_targets, seed)`."""
    targets = map_targets(table, n_targets, seed)
    return top_cells(table.centre, targets[top_needed(table, targets, progress)])


def cells_of(centre, targets, shape=CELLS):
    """(rows, columns) of the cells (`geometry.direction_cell`) of targets (T, 3) seen from
    the COIN centre, NumPy."""
    cell = direction_cell(*elevation_azimuth(np.asarray(targets) - centre), shape)
    return tuple(np.asarray(i) for i in cell)


def top_cells(centre, needed, shape=CELLS, grow: int = GROW) -> np.ndarray:
    """The map (shape, bool): the cells of the targets (N, 3) that needed the over-the-top
    turn (`top_needed`), `grown` `grow` times."""
    marked = np.zeros(shape, bool)
    marked[cells_of(centre, needed, shape)] = True
    for _ in range(grow):
        marked = grown(marked)
    return marked


def grown(marked: np.ndarray) -> np.ndarray:
    """The marked cells (E, A) and their eight neighbours; azimuth wraps around."""
    padded = np.pad(marked, ((1, 1), (0, 0)))
    near = np.zeros_like(padded)
    for rows in (-1, 0, 1):
        for columns in (-1, 0, 1):
            near |= np.roll(padded, (rows, columns), (0, 1))
    return near[1:-1]
