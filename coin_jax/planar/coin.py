"""COIN online solve (paper II.C, II.F): rotated training posture -> Newton, batched.

A target P lies on the circle R = |P| at beta = atan2(Py, Px). The training fit gives the
global posture q*(R) on a training ray at angle a; rotating every link by beta - a puts the
tip on P (eq 12-14), and Newton on the KKT system finishes from there.

Methods:
  paper: the x-axis ray only, its single degree-10 fit, one warm start, the training
      multipliers lam*(R) and plain Newton, as the paper does.
  coin (default): the piecewise fits of all rays and their mirror images (ray a mirrored is
      ray -a, with posture -q*); the `n_candidates` rays nearest to beta are all tried in one
      batch and the lowest-eta converged minimum wins. The multipliers start from their
      least-squares estimate at the rotated posture, since eta is not rotation invariant.
Within joint limits (an arm with `has_limits`) every candidate is moved inside the limits
and solved by the interior point (`planar.limits`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from ..core.fallback import FALLBACK_SEEDS, as_numpy, retry_failures
from ..core.fits import PolyFit, evaluate_fit
from ..core.solution import Solution, SolverOptions
from .arm import PlanarArm
from .multistart import check_targets, multistart_solve, solve_candidates
from .problem import multiplier_estimate
from .training import TrainingTable

METHODS = ("coin", "paper")
DEFAULT_CANDIDATES = 4


def warm_starts(arm: PlanarArm, fit: PolyFit, directions, targets, n_candidates: int,
                extra_targets=None, extra_q=None):
    """Rotated training postures for targets (T, 2): q0 (T, C, n), lam0 (T, C, 2).

    `fit` has a leading ray axis matching `directions` (D,). The candidates are the
    n_candidates nearest of the 2D rays {a_d} and their mirrors {-a_d}; with extra samples
    (answers the fallback found, E > 0) also the nearest one, rotated onto the target's beta.
    """
    n = arm.n
    radius = jnp.linalg.norm(targets, axis=-1)
    beta = jnp.arctan2(targets[:, 1], targets[:, 0])
    ray_angle = jnp.concatenate([directions, -directions])
    ray_index = jnp.concatenate([jnp.arange(len(directions))] * 2)
    ray_sign = jnp.concatenate([jnp.ones(len(directions)), -jnp.ones(len(directions))])
    distance = jnp.abs(wrap_angle(beta[:, None] - ray_angle))
    nearest = jax.lax.top_k(-distance, n_candidates)[1]  # (T, C)

    def posture(r, b, c):
        q_star = evaluate_fit(fit, r, ray_index[c])[:n]
        return ray_sign[c] * q_star + b - ray_angle[c]  # mirror, then rotate by beta - a

    q0 = jax.vmap(jax.vmap(posture, (None, None, 0)))(radius, beta, nearest)
    if extra_targets is not None and extra_targets.shape[0]:
        gap = jnp.linalg.norm(targets[:, None] - extra_targets[None], axis=-1)
        e = jnp.argmin(gap, axis=1)
        turn = beta - jnp.arctan2(extra_targets[e, 1], extra_targets[e, 0])
        q0 = jnp.concatenate([q0, (extra_q[e] + turn[:, None])[:, None]], 1)
    return q0, multiplier_estimate(arm, q0)


def paper_warm_start(arm: PlanarArm, fit: PolyFit, targets):
    """The paper's warm start: x-axis posture rotated by beta, lam := lam*(R) (before eq 16).
    Returns q0 (T, 1, n), lam0 (T, 1, 2)."""
    n = arm.n
    sigma = jax.vmap(evaluate_fit, (None, 0))(fit, jnp.linalg.norm(targets, axis=-1))
    beta = jnp.arctan2(targets[:, 1], targets[:, 0])
    return (sigma[:, None, :n] + beta[:, None, None]), sigma[:, None, n:]


@jax.jit(static_argnames=("n_candidates", "options"))
def coin_batch(arm, rays, targets, n_candidates, options):
    q0, lam0 = warm_starts(arm, rays["fits"], rays["directions"], targets, n_candidates,
                           rays["extra_targets"], rays["extra_q"])
    return solve_candidates(arm, targets, q0, lam0, options)


@jax.jit(static_argnames=("options",))
def paper_batch(arm, fit, targets, options):
    q0, lam0 = paper_warm_start(arm, fit, targets)
    return solve_candidates(arm, targets, q0, lam0, options)


def coin_solve(table: TrainingTable, targets, *, method: str = "coin",
               options: SolverOptions = SolverOptions(),
               n_candidates: int = DEFAULT_CANDIDATES) -> Solution:
    """Solve targets of shape (T, 2) (metres, arm base frame) in one jitted call."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    targets = check_targets(targets)
    if method == "paper":  # the paper's plain Newton iteration
        if table.arm.has_limits:
            raise ValueError("method 'paper': the paper's method has no joint limits (solve "
                             "without_limits(arm), or use method 'coin')")
        return paper_batch(table.arm, table.device["paper_fit"], targets,
                            dataclasses.replace(options, inertia_correction=False))
    return coin_batch(table.arm, ray_arrays(table), targets,
                      candidate_count(table, n_candidates), options)


def ray_arrays(table: TrainingTable) -> dict:
    return {k: table.device[k] for k in ("fits", "directions", "extra_targets", "extra_q")}


def candidate_count(table: TrainingTable, n_candidates: int) -> int:
    """The rays tried per target: n_candidates, at most the table's 2D rays (and mirrors)."""
    if n_candidates < 1:
        raise ValueError(f"n_candidates: expected >= 1, got {n_candidates}")
    return min(n_candidates, 2 * len(table.directions))


def candidate_starts(table: TrainingTable, targets, n_candidates: int = DEFAULT_CANDIDATES):
    """The default method's warm starts for targets (T, 2): q0 (T, C, n), lam0 (T, C, 2)
    (what `coin_solve` starts Newton from; peers in the benchmark start from them too)."""
    rays = ray_arrays(table)
    return warm_starts(table.arm, rays["fits"], rays["directions"], check_targets(targets),
                       candidate_count(table, n_candidates), rays["extra_targets"],
                       rays["extra_q"])


def solve_with_fallback(table: TrainingTable, targets, *, method: str = "coin",
                        options: SolverOptions = SolverOptions(),
                        n_candidates: int = DEFAULT_CANDIDATES, fallback_seeds: int = FALLBACK_SEEDS,
                        seed: int = 0, progress: bool = False, solver=None):
    """COIN, then a small multistart on the compacted batch of the targets it failed.

    Targets that are unreachable or not finite are not retried. Returns the merged
    `Solution` (NumPy arrays) and the `SolvePath` of every task. `solver` replaces `coin_solve`
    for the first pass (same signature; e.g. `sharding.coin_solve_sharded` with devices).
    """
    targets = np.asarray(check_targets(targets))
    sol = as_numpy((solver or coin_solve)(table, targets, method=method, options=options,
                                          n_candidates=n_candidates))
    path = retry_failures(sol, targets, lambda t: multistart_solve(
        table.arm, t, n_seeds=fallback_seeds, seed=seed, progress=progress))
    return sol, path
