"""Spatial COIN online (paper II.F, Fig 7): the yaw + pitch warm start from the nearest
training rays, a multistart fallback and online table updates.

The paper trains along the x-axis only and turns that training posture by a pitch beta and a
yaw gamma about the COIN centre, where the first joint's vertical (yaw) axis meets the second
joint's horizontal (pitch) axis; a chain without that pair cannot use it (`coin_centre`).
One axis is not enough to be global: the tilting moment about the lateral axis is not
invariant under yaw, so the optimal posture changes with the target's azimuth as well as its
elevation (as for the planar arm, docs/design.md). The default therefore trains along K rays
on a grid of elevations and azimuths (`geometry.sphere_directions`; ray 0 is the x-axis, so the
paper's one-ray method stays available as `method="paper"` or one-ray training) and warm-
starts every target from its nearest rays; targets whose warm starts all fail get a small
multistart (`solve_with_fallback`), whose answers the table can remember
(`SpatialTable.with_extra_samples`).

Measured on spatial11 (2,000 random targets over the whole workspace, bench/spatial_global.py;
a 40-radius x 128-seed table; share reaching the 32-seed multistart optimum, no fallback):
the paper's x-axis ray turned directly and over the top reaches 97.35 %. With the default
22 rays (`sphere_directions(5, 8)`), `python bench/spatial_global.py --preset spatial11|turntable4
--sweep [--target-seed 2]` (2026-12-16, 2-core Intel Xeon VM, CPU, float64; lanes = warm starts
per target; two sets of 2,000 targets each):

    rays tried, turns, samples    lanes         spatial11        turntable4
    1 direct                          1   96.30 / 96.15 %   83.65 / 83.40 %
    1 both                            2   98.75 / 98.95 %       100 / 100 %
    3 direct                          3   99.70 / 99.95 %       100 / 100 %
    2 both                            4   99.90 / 99.90 %       100 / 100 %
    3 direct + 2 samples              5     99.75 / 100 %       100 / 100 %
    2 both + 1 sample                 5   99.90 / 99.95 %       100 / 100 %
    2 both + 2 samples (default)      6       100 / 100 %       100 / 100 %
    3 both                            6     100 / 99.95 %       100 / 100 %
    3 both + 2 samples                8       100 / 100 %       100 / 100 %

The default is the only configuration of fewer than 8 lanes at 100 % on both arms and both
target sets (median 7 Newton iterations on spatial11, 8 with 3 rays); through its samples come
an updated table's extra samples and, on a limited chain, postures inside the limits (the whole
sweep: docs/spatial.md). The over-the-top pair is needed on few targets, though, and costs
about half of the iterations: a ray table learns at training where it is needed (`top_map`),
and by default COIN turns over the top only there (`over_the_top=True`: everywhere). On 600
targets (24 x 64 tables, rays ranked by angle alone) 6 rays (`sphere_directions(3, 4)`) with
the 3 nearest and both turns also reached 100 %, but direct turns only 99.67 % (22 rays:
100 %), in a median 9 iterations against 6: more rays mainly buy margin and fewer
iterations; training cost grows with K.

Every table also warm-starts from its nearest solved samples in task space (ray samples,
atlas samples, extra samples; `atlas.neighbour_starts`), as they are: within the joint limits
and in the basin of a target close by, where a turned posture may be neither (an atlas table,
`training`, has no rays and only these). `solve_with_fallback` then restarts the answers that meet a
limit of a wide joint from the other limit (`atlas.improve_by_hops`: a cheap catch of worse
local minima) before the multistart takes the targets where nothing converged.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..core.batching import chunked, map_blocks
from ..core.fallback import FALLBACK_SEEDS, as_numpy, retry_failures
from ..core.fits import evaluate_fit
from ..core.selection import best_candidate, second_best
from ..core.solution import Solution, SolverOptions
from .atlas import improve_by_hops, neighbour_starts
from .chain import SpatialChain
from .geometry import direction_cell, elevation_azimuth, pitch_circle, rotate_posture, turnable
from .newton import BLOCK, check_targets, floor_array, multistart_solve, solve_lanes
from .problem import TippingAxis, lateral_axis, multiplier_estimate

if TYPE_CHECKING:  # training learns its over-the-top map with COIN (`top_map`)
    from .training import SpatialTable, WarmStartData

METHODS = ("coin", "paper")
DEFAULT_CANDIDATES = 2   # nearest rays tried per target, each turned directly and over the top
# targets per jitted call: large batches share one compiled shape, and the warm starts of
# 10,000 spatial11 targets in one call stalled inside XLA's CPU runtime (jax 0.10.2, 0 % CPU)
CHUNK = 2048
# nearest samples tried per target: a ray table's rotated rays do most of the work; an
# atlas has only its samples (Panda, a 2,000-sample atlas, 200 targets: the 4 nearest reached
# the 512-seed optimum on 92 %, 8: 97.5 %, 16: 97.5 %, 8 with distinct postures: 98.5 %)
DEFAULT_NEIGHBOURS = {"rays": 2, "atlas": 8}


def warm_starts(chain: SpatialChain, data: WarmStartData, centre, target, axis=None,
                n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool | None = None,
                n_neighbours: int | None = None):
    """Warm starts for one target (3,), q0 (C, n) and lam0 (C, 3).

    Rays (Fig 7): the training postures at R = |P - c| of the n_candidates rays nearest to
    the target's direction (by angle), each turned onto it (`rotate_posture`), directly and
    over the top: with `over_the_top` None where the table's map says (`data.top_cells`,
    `top_map`; elsewhere those starts are NaN, lanes that cost no iterations), True always,
    False never. Rays whose posture the turn cannot put exactly on the target's direction
    (`turnable`) rank after all others; lam0 by least squares.
    Samples: the optima of the n_neighbours nearest samples with distinct postures, as they
    are, with their lam (`atlas.neighbour_starts`; default `DEFAULT_NEIGHBOURS` of the
    table's kind): within the limits, and in the basin of a target close by.
    C = min(n_neighbours, S) + min(n_candidates, K) (twice that over the top)."""
    n_rays = data.directions.shape[0]
    n_neighbours = min(DEFAULT_NEIGHBOURS["rays" if n_rays else "atlas"]
                       if n_neighbours is None else n_neighbours, data.samples.shape[0])
    q0, lam0 = [], []
    if n_neighbours:
        q_near, lam_near = neighbour_starts(chain, data.samples, data.sample_q, data.sample_lam,
                                            target, n_neighbours)
        q0.append(q_near)
        lam0.append(lam_near)
    if n_rays:
        d = target - centre
        radius = jnp.linalg.norm(d)
        u = d / jnp.maximum(radius, jnp.finfo(radius.dtype).tiny)
        beta, gamma = elevation_azimuth(u)
        q_rays = jax.vmap(lambda k: evaluate_fit(data.fits, radius, k)[:chain.n])(
            jnp.arange(n_rays))
        # ranked by each ray's nominal tip, centre + R d_k: no kinematics for the rays not taken
        exact = jax.vmap(lambda q, d: turnable(pitch_circle(chain, centre, q, centre + radius * d),
                                               beta))(q_rays, data.directions)
        # cos(angle) is in [-1, 1]: rays whose turn is exact rank before all others
        nearest = jax.lax.top_k(data.directions @ u + 3.0 * exact,
                                min(n_candidates, n_rays))[1]
        turn = jax.vmap(rotate_posture, (None, None, 0, None, None, None))
        for flip in (False, True) if over_the_top is not False else (False,):
            q = turn(chain, centre, q_rays[nearest], beta, gamma, flip)
            if flip and over_the_top is None:
                tried = data.top_cells[direction_cell(beta, gamma, data.top_cells.shape)]
                q = jnp.where(tried, q, jnp.nan)
            q0.append(q)
            lam0.append(jax.vmap(multiplier_estimate, (None, 0, None))(chain, q, axis))
    return jnp.concatenate(q0), jnp.concatenate(lam0)


def coin_lanes(chain, data: WarmStartData, centre, targets, options, axis,
               n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool | None = None,
               n_neighbours: int | None = None, floor=None) -> Solution:
    """Every warm start of every target (T, 3) (`warm_starts`, in blocks) solved as one
    compacted Newton batch, above `floor` where given: a Solution (T, C, ...)
    (`newton.solve_lanes`; a start with a joint below the floor ends at 0 iterations)."""
    q0, lam0 = map_blocks(lambda t: warm_starts(chain, data, centre, t, axis, n_candidates,
                                                over_the_top, n_neighbours), (targets,), BLOCK)
    return solve_lanes(chain, targets, q0, lam0, options, axis, floor)


@jax.jit(static_argnames=("options", "n_candidates", "over_the_top", "n_neighbours"))
def coin_batch(chain, data: WarmStartData, centre, targets, options, axis,
               n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool | None = None,
               n_neighbours: int | None = None, floor=None):
    """`coin_lanes`, then the lowest-eta converged strict minimum per target
    (`best_candidate`)."""
    return best_candidate(coin_lanes(chain, data, centre, targets, options, axis, n_candidates,
                                     over_the_top, n_neighbours, floor))


@jax.jit(static_argnames=("options",))
def _coin_minima(chain, data: WarmStartData, centre, targets, options, axis, floor):
    lanes = coin_lanes(chain, data, centre, targets, options, axis, floor=floor)
    return best_candidate(lanes), *jax.vmap(second_best)(lanes)


def coin_minima(table: SpatialTable, targets, options: SolverOptions = SolverOptions(),
                axis: TippingAxis | None = None):
    """The default method's answer per target (T, 3), as `coin_solve`'s, and the best of its
    candidates' minima of another eta (a second family of optima, `selection.second_best`):
    (best, second, found (T,)), NumPy. Keyed tracking starts from both."""
    data, _, _, axis, floor = coin_arguments(table, "coin", DEFAULT_CANDIDATES, axis, None, None)
    return chunked(lambda t: _coin_minima(table.arm, data, table.centre, t, options, axis, floor),
                   check_targets(targets), CHUNK, fill=np.nan)


def coin_solve(table: SpatialTable, targets, *, method: str = "coin",
               options: SolverOptions = SolverOptions(), n_candidates: int = DEFAULT_CANDIDATES,
               axis: TippingAxis | None = None, over_the_top: bool | None = None,
               n_neighbours: int | None = None) -> Solution:
    """COIN for targets (T, 3) in the base frame: one jitted call per CHUNK targets (NumPy
    results; `core.batching.chunked` pads the last chunk, so large batches share one
    compiled shape).

    coin (default): every warm start of `warm_starts` (the n_candidates nearest rays turned
        directly and over the top, the latter by default only where the table's map says,
        and the n_neighbours nearest samples), all in one batch; the lowest-eta converged
        minimum wins. The map (`top_map`) was learned for the default n_candidates, the
        lateral axis and the table's arm as trained: other candidates or an axis turn over
        the top everywhere. With a payload (`tip_force`) the map kept every target's best on
        spatial11 (2 and 5 kg at the tip, 0 of 2,000 random targets lost it, docs/spatial.md);
        over_the_top=True turns everywhere.
    paper: the x-axis ray alone (Fig 7's warm start), turned directly and over the top (ray
        tables only).
    A table trained with a floor (`table.floor`) is solved above it: every joint origin
    stays above the plane, and a target below it is unreachable."""
    data, n_candidates, over_the_top, axis, floor = coin_arguments(
        table, method, n_candidates, axis, over_the_top, n_neighbours)
    return chunked(
        lambda t: coin_batch(table.arm, data, table.centre, t, options, axis, n_candidates,
                             over_the_top, n_neighbours, floor),
        check_targets(targets), CHUNK, fill=np.nan)


def coin_arguments(table: SpatialTable, method, n_candidates, axis, over_the_top, n_neighbours):
    """`coin_solve`'s checks (ValueError naming the argument), and what `coin_batch` takes
    besides chain, centre, targets and options: (data, n_candidates, over_the_top, axis,
    floor) for `method`; over_the_top None (the table's map) becomes True with candidates or
    an axis the map was not learned for."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if n_candidates < 1:
        raise ValueError(f"n_candidates: expected >= 1, got {n_candidates}")
    if n_neighbours is not None and n_neighbours < 0:
        raise ValueError(f"n_neighbours: expected >= 0, got {n_neighbours}")
    if over_the_top not in (None, True, False):  # numpy bools too; a jit's static argument
        raise ValueError(f"over_the_top: expected None, True or False, got {over_the_top!r}")
    axis = lateral_axis() if axis is None else axis
    # the map was learned for the default candidates about the lateral axis (`top_map`)
    lateral = all(np.array_equal(np.asarray(a), b) for a, b in zip(axis, lateral_axis()))
    if over_the_top is None and (n_candidates != DEFAULT_CANDIDATES or not lateral):
        over_the_top = True
    over_the_top = over_the_top if over_the_top is None else bool(over_the_top)
    if method == "paper":  # the x-axis ray alone, turned directly and over the top
        return table.paper_fit(), 1, True, axis, floor_array(table.floor)
    return table.device, n_candidates, over_the_top, axis, floor_array(table.floor)


def solve_with_fallback(table: SpatialTable, targets, *, method: str = "coin",
                        options: SolverOptions = SolverOptions(),
                        n_candidates: int = DEFAULT_CANDIDATES, fallback_seeds: int = FALLBACK_SEEDS,
                        seed: int = 0, progress: bool = False, axis: TippingAxis | None = None,
                        over_the_top: bool | None = None, n_neighbours: int | None = None,
                        solver=None):
    """COIN, then seam hops of the answers at a wide joint's limit (`atlas.improve_by_hops`;
    not for method paper), then a small multistart (II.E) on the compacted batch of the
    targets whose candidates all failed; unreachable or non-finite targets are not retried.
    Returns the merged `Solution` (NumPy arrays) and the `SolvePath` per task (a hop keeps
    WARM_START); store the fallback's answers with `SpatialTable.with_extra_samples`.
    `solver` replaces `coin_solve` for the first pass (same signature; e.g.
    `sharding.coin_solve_sharded` with devices)."""
    targets = check_targets(targets)
    sol = as_numpy((solver or coin_solve)(table, targets, method=method, options=options,
                                          n_candidates=n_candidates, axis=axis,
                                          over_the_top=over_the_top,
                                          n_neighbours=n_neighbours))
    axis = lateral_axis() if axis is None else axis
    if method != "paper":
        improve_by_hops(table.arm, targets, sol, options, axis, table.floor)
    path = retry_failures(sol, targets, lambda t: multistart_solve(
        table.arm, t, n_seeds=fallback_seeds, seed=seed, progress=progress, axis=axis,
        floor=table.floor))
    return sol, path
