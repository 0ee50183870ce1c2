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
22 rays (`sphere_directions(5, 8)`): the nearest ray, both turns, 98.75 %; the 2 nearest,
both turns, 99.90 %; the 3 nearest, direct turn only, 99.70 % (6 nearest: 99.95 %); the 3
nearest with both turns (6 candidates, the default) 100 %, median 8 Newton iterations, at
about twice the cost of 3 candidates. On 600 targets (24 x 64 tables, rays ranked by angle
alone) 6 rays (`sphere_directions(3, 4)`) with the 3 nearest and both turns also reached
100 %, but direct turns only 99.67 % (22 rays: 100 %), in a median 9 iterations against 6:
more rays mainly buy margin and fewer iterations; training cost grows with K.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.fallback import FALLBACK_SEEDS, as_numpy, retry_failures
from ..core.fits import evaluate_fit
from ..core.selection import best_candidate
from ..core.solution import Solution, SolverOptions
from .chain import SpatialChain
from .geometry import pitch_circle, rotate_posture, turnable
from .newton import check_targets, multistart_solve, newton_solve
from .problem import TippingAxis, lateral_axis, multiplier_estimate
from .training import RayFit, SpatialTable

METHODS = ("coin", "paper")
DEFAULT_CANDIDATES = 3   # nearest rays tried per target, each turned directly and over the top


def warm_starts(chain: SpatialChain, fit: RayFit, centre, target, axis=None,
                n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool = True):
    """Fig 7 warm starts for one target (3,), q0 (C, n) and lam0 (C, 3) by least squares.

    The training postures at R = |P - c| of the n_candidates rays nearest to the target's
    direction (by angle), each turned onto it (`rotate_posture`), directly and, with
    `over_the_top`, also over the top; rays whose posture the turn cannot put exactly on the
    target's direction (`turnable`) rank after all others. With extra samples also the
    nearest one (by distance), turned onto the target's direction.
    C = min(n_candidates, K) (twice that over the top), + 1 with extra samples."""
    d = target - centre
    radius = jnp.linalg.norm(d)
    u = d / jnp.maximum(radius, jnp.finfo(radius.dtype).tiny)
    beta = jnp.arctan2(u[1], jnp.hypot(u[0], u[2]))
    gamma = jnp.arctan2(u[2], u[0])
    n_rays = min(n_candidates, fit.directions.shape[0])
    q_rays = jax.vmap(lambda k: evaluate_fit(fit.fits, radius, k)[:chain.n])(
        jnp.arange(fit.directions.shape[0]))
    exact = jax.vmap(lambda q: turnable(pitch_circle(chain, centre, q), beta))(q_rays)
    # cos(angle) is in [-1, 1]: rays whose turn is exact rank before all others
    nearest = jax.lax.top_k(fit.directions @ u + 3.0 * exact, n_rays)[1]
    q_train = q_rays[nearest]
    turn = jax.vmap(rotate_posture, (None, None, 0, None, None, None))
    q0 = [turn(chain, centre, q_train, beta, gamma, flip)
          for flip in ((False, True) if over_the_top else (False,))]
    if fit.extra_targets.shape[0]:
        e = jnp.argmin(jnp.linalg.norm(fit.extra_targets - target, axis=-1))
        q0.append(rotate_posture(chain, centre, fit.extra_q[e], beta, gamma)[None])
    q0 = jnp.concatenate(q0)
    return q0, jax.vmap(multiplier_estimate, (None, 0, None))(chain, q0, axis)


@jax.jit(static_argnames=("options", "n_candidates", "over_the_top"))
def coin_batch(chain, fit: RayFit, centre, targets, options, axis,
               n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool = True):
    """Every candidate of every target (T, 3) as one flat vmapped Newton batch, then the
    lowest-eta converged strict minimum per target (`best_candidate`)."""
    q0, lam0 = jax.vmap(warm_starts, (None, None, None, 0, None, None, None))(
        chain, fit, centre, targets, axis, n_candidates, over_the_top)
    t, c, n = q0.shape
    flat = jax.vmap(newton_solve, (None, 0, 0, 0, None, None))(
        chain, jnp.repeat(targets, c, 0), q0.reshape(t * c, n), lam0.reshape(t * c, 3),
        options, axis)
    return best_candidate(jax.tree_util.tree_map(lambda x: x.reshape(t, c, *x.shape[1:]), flat))


def coin_solve(table: SpatialTable, targets, *, method: str = "coin",
               options: SolverOptions = SolverOptions(), n_candidates: int = DEFAULT_CANDIDATES,
               axis: TippingAxis | None = None, over_the_top: bool = True) -> Solution:
    """COIN for targets (T, 3) in the base frame, one jitted call.

    coin (default): the n_candidates nearest rays (and the nearest extra sample) of every
        target, each turned directly and (`over_the_top`) over the top, all in one batch; the
        lowest-eta converged minimum wins.
    paper: the x-axis ray alone (Fig 7's warm start), turned directly and over the top."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if n_candidates < 1:
        raise ValueError(f"n_candidates: expected >= 1, got {n_candidates}")
    axis = lateral_axis() if axis is None else axis
    paper = method == "paper"
    return coin_batch(table.arm, table.paper_fit() if paper else table.device,
                      jnp.asarray(table.centre), check_targets(targets), options, axis,
                      1 if paper else n_candidates, paper or over_the_top)


def solve_with_fallback(table: SpatialTable, targets, *, method: str = "coin",
                        options: SolverOptions = SolverOptions(),
                        n_candidates: int = DEFAULT_CANDIDATES, fallback_seeds: int = FALLBACK_SEEDS,
                        seed: int = 0, progress: bool = False, axis: TippingAxis | None = None,
                        over_the_top: bool = True):
    """COIN, then a small multistart (II.E) on the compacted batch of the targets whose
    candidates all failed; unreachable or non-finite targets are not retried. Returns the
    merged `Solution` (NumPy arrays) and the `SolvePath` per task; store the fallback's
    answers with `SpatialTable.with_extra_samples`."""
    targets = np.asarray(check_targets(targets))
    sol = as_numpy(coin_solve(table, targets, method=method, options=options,
                              n_candidates=n_candidates, axis=axis, over_the_top=over_the_top))
    path = retry_failures(sol, targets, lambda t: multistart_solve(
        table.arm, t, n_seeds=fallback_seeds, seed=seed, progress=progress, axis=axis))
    return sol, path
