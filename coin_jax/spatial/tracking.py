"""Vectorised trajectory tracking with spatial COIN (paper Fig 5, Fig 7).

Three modes:
  coin: every waypoint is an independent task of `coin_solve` (the nearest training
      rays' postures turned by yaw + pitch onto it), all in one vmapped batch.
  keyed: every `stride`-th waypoint and the last (the keys) by COIN, keeping each key's best
      minimum and its best one of another eta (`coin.coin_minima`); then every waypoint
      between two keys by Newton from those (two to four lanes; the lowest-eta converged
      minimum wins), a waypoint where none converges by `coin_solve`. Families of optima
      continue between neighbouring waypoints, so the keys' minima start in the right basins,
      a few iterations away. It assumes that the global optimum between two keys belongs to a
      family that is the best or second best at one of them: on `coin-jax track`'s default
      spatial11 knot, a family second at both keys is the best at four waypoints between
      them, which the keys' best minima alone missed (docs/spatial.md).
  continuation: the first waypoint by COIN, then a `lax.scan` warm-starts every waypoint from
      the previous solution (a local tracker: it follows one branch even where the global
      optimum switches to another).
Jumps, where consecutive postures differ by far more than their neighbours do, flag where
the tracked optimum changed branch.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from ..core.fits import find_jumps
from ..core.selection import best_candidate, best_of
from ..core.solution import Solution, SolverOptions, Status
from .atlas import solve_from
from .coin import coin_minima, coin_solve, warm_starts
from .newton import check_targets, floor_array, newton_solve
from .problem import lateral_axis
from .training import SpatialTable

MODES = ("coin", "keyed", "continuation")
KEY_STRIDE = 8  # waypoints per key in keyed mode (docs/spatial.md: 4 to 32 measured)
# the lanes between the keys: one call of up to BETWEEN_CHUNK lanes (the default knot's 1,352
# padded to 2,048 with NaN targets) in blocks of BETWEEN_BLOCK lanes, not the wide blocks a
# batch of 2,048 gets (`newton.lane_block`), after a first pass of BETWEEN_FIRST_PASS
# iterations: from a neighbour's minimum 83 % of the lanes converge in 3-4, and the compacted
# tail finishes the 2 % that run past 12 (0.88x the time of the earlier calls of 512 lanes;
# blocks of 16 instead of 64 then 0.91-0.92x, identical answers, docs/spatial.md)
BETWEEN_CHUNK = 2048
BETWEEN_FIRST_PASS = 4
BETWEEN_BLOCK = 16


def trefoil(n_points: int, centre, distance: float, size: float):
    """A trefoil knot (x, y, z) = (sin t + 2 sin 2t, cos t - 2 cos 2t, -sin 3t) * size, its
    main plane facing the arm (knot x -> lateral z, knot y -> up y, knot z -> depth x) and its
    middle `distance` ahead of `centre`. (n_points, 3)."""
    t = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False)
    knot = np.stack([-np.sin(3 * t), np.cos(t) - 2 * np.cos(2 * t), np.sin(t) + 2 * np.sin(2 * t)], 1)
    return np.asarray(centre) + [distance, 0.0, 0.0] + size * knot


def circle(n_points: int, centre, distance: float, size: float):
    """A vertical circle of radius `size` facing the arm, `distance` ahead of `centre`."""
    t = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False)
    return np.asarray(centre) + np.stack([np.full_like(t, distance), size * np.sin(t),
                                          size * np.cos(t)], 1)


def line(n_points: int, centre, distance: float, size: float):
    """A lateral line of length 2 size, `distance` ahead of `centre`."""
    s = np.linspace(-size, size, n_points)
    return np.asarray(centre) + np.stack([np.full_like(s, distance), np.zeros_like(s), s], 1)


TRAJECTORIES = {"trefoil": trefoil, "circle": circle, "line": line}
# `coin-jax track`'s built-in trajectories by default: the middle DISTANCE and the size SIZE
# times the table's reach (`table_reach`) from its COIN centre
DISTANCE, SIZE = 0.55, 0.05


def table_reach(table: SpatialTable) -> float:
    """The reach a table was trained for: its last radius is 0.95 of it
    (`training.default_radii`)."""
    return float(table.radii[-1] / 0.95)


def default_knot(table: SpatialTable, n_points: int = 500):
    """`coin-jax track`'s default trajectory for a table: `trefoil` of n_points waypoints,
    DISTANCE and SIZE of its reach."""
    reach = table_reach(table)
    return trefoil(n_points, table.centre, DISTANCE * reach, SIZE * reach)


class Track(NamedTuple):
    solution: Solution   # per waypoint (P, ...)
    jumps: np.ndarray    # (P,) bool: waypoint k's posture jumped from waypoint k-1's


@jax.jit(static_argnames=("options",))
def _continuation(chain, fit, centre, points, options, axis, floor):
    q0, lam0 = warm_starts(chain, fit, centre, points[0], axis)
    first = jax.vmap(newton_solve, (None, None, 0, 0, None, None, None))(
        chain, points[0], q0, lam0, options, axis, floor)
    first = best_of(first)

    def follow(prev, point):
        sol = newton_solve(chain, point, prev.q, prev.lam, options, axis, floor)
        return sol, sol

    _, rest = jax.lax.scan(follow, first, points[1:])
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), first, rest)


def key_points(n_points: int, stride: int) -> np.ndarray:
    """The keys of keyed mode: every `stride`-th of n_points waypoints and the last one."""
    if stride < 1:
        raise ValueError(f"stride: expected >= 1, got {stride}")
    return np.union1d(np.arange(0, n_points, stride), [n_points - 1])


_best_candidate = jax.jit(best_candidate)


def _keyed(table: SpatialTable, points, options, axis, stride: int) -> Solution:
    """Keyed mode (module doc): NumPy results for every waypoint."""
    keys = key_points(len(points), stride)
    best, second, found = coin_minima(table, points[keys], options, axis)
    sol = Solution(*(np.empty((len(points), *x.shape[1:]), x.dtype) for x in best))
    for field, x in zip(sol, best):
        field[keys] = x
    between = np.setdiff1d(np.arange(len(points)), keys)
    if not between.size:
        return sol
    after = np.searchsorted(keys, between)  # keys[after - 1] < waypoint < keys[after]
    # the lanes: (waypoint, start) for both keys' best minima and the second ones they have
    slot_key = np.stack([after - 1, after, after - 1, after], 1)  # (B, 4)
    used = np.concatenate([np.ones((len(between), 2), bool), found[slot_key[:, 2:]]], 1)
    task, slot = np.nonzero(used)
    key, second_slot = slot_key[task, slot], slot >= 2
    q0 = np.where(second_slot[:, None], second.q[key], best.q[key])
    lam0 = np.where(second_slot[:, None], second.lam[key], best.lam[key])
    lanes = solve_from(table.arm, points[between[task]], q0[:, None], lam0[:, None], options,
                       axis, BETWEEN_CHUNK, table.floor, BETWEEN_FIRST_PASS, BETWEEN_BLOCK)
    # back to (B, 4) candidates; an unused slot is never chosen (`best_of`: slot 0 is used)
    grid = Solution(*(np.zeros((len(between), 4, *f.shape[1:]), f.dtype) for f in lanes))
    for g, f in zip(grid, lanes):
        g[task, slot] = f
    grid.status[~used] = Status.MAX_ITER
    mid = Solution(*(np.asarray(x) for x in _best_candidate(grid)))
    for field, x in zip(sol, mid):
        field[between] = x
    failed = between[mid.status != Status.CONVERGED]
    if failed.size:  # no key's start converged there: COIN's own starts
        for field, x in zip(sol, coin_solve(table, points[failed], options=options, axis=axis)):
            field[failed] = x
    return sol


def track(table: SpatialTable, points, mode: str = "coin",
          options: SolverOptions = SolverOptions(), axis=None, stride: int = KEY_STRIDE
          ) -> Track:
    """Solve every waypoint (P, 3) of a trajectory; see the module doc for the modes
    (`stride`: waypoints per key in keyed mode). Above the table's floor where it has one
    (`SpatialTable.floor`)."""
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    points = check_targets(points)
    axis = lateral_axis() if axis is None else axis
    if mode == "keyed":
        sol = _keyed(table, points, options, axis, stride)
    elif mode == "coin":  # coin_solve itself: one compilation serves both
        sol = coin_solve(table, points, options=options, axis=axis)
    else:
        sol = _continuation(table.arm, table.device, jnp.asarray(table.centre), points, options,
                            axis, floor_array(table.floor))
    sol = Solution(*(np.asarray(x) for x in sol))
    q = np.cumsum(np.concatenate([sol.q[:1], np.asarray(wrap_angle(np.diff(sol.q, axis=0)))]), 0)
    jumps = np.zeros(len(points), bool)
    jumps[find_jumps(q)] = True
    return Track(sol, jumps)


def summary(result: Track) -> dict:
    """Counts of the statuses, jumps, and the iteration range."""
    sol = result.solution
    return {"points": int(len(sol.status)),
            "converged": int(np.sum(sol.status == Status.CONVERGED)),
            "jumps": int(result.jumps.sum()),
            "iterations_median": float(np.median(sol.iterations)),
            "iterations_max": int(np.max(sol.iterations))}
