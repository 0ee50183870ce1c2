"""COIN online solve (paper II.C, II.F): rotated training posture -> Newton, batched.

A target P lies on the circle R = |P| at beta = atan2(Py, Px). The training fit gives the
global posture q*(R) on the x-axis; rotating every link by beta (q = q* + beta) puts the tip
on P (eq 12-14), and Newton on the KKT system finishes from there.

Methods:
  paper: one warm start, the training multipliers lam*(R) and the single degree-10 fit.
  coin (default): the piecewise fit, and both mirror branches (q* and -q*, DESIGN.md fact 1)
      as two candidates in the same batch; the best converged strict minimum wins. The
      multipliers start from their least-squares estimate at the rotated posture.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .arm import PlanarArm
from .multistart import best_candidate
from .newton import SolverOptions, Solution, newton_solve
from .problem import multiplier_estimate
from .training import PolyFit, TrainingTable, evaluate_fit

METHODS = ("coin", "paper")


def warm_starts(arm: PlanarArm, fit: PolyFit, targets, mirror: bool, paper_multipliers: bool):
    """Rotated training postures for targets (T, 2): q0 (T, C, n), lam0 (T, C, 2).

    C = 2 with the mirror branch, else 1.
    """
    n = arm.n
    radius = jnp.linalg.norm(targets, axis=-1)
    beta = jnp.arctan2(targets[:, 1], targets[:, 0])
    sigma = jax.vmap(evaluate_fit, (None, 0))(fit, radius)
    q_star, lam_star = sigma[:, :n], sigma[:, n:]
    branches = [(q_star, lam_star)]
    if mirror:
        branches.append((-q_star, lam_star * jnp.array([1.0, -1.0])))
    q0 = jnp.stack([q + beta[:, None] for q, _ in branches], 1)
    if paper_multipliers:
        lam0 = jnp.stack([lam for _, lam in branches], 1)  # lam := lam* (paper, before eq 16)
    else:
        lam0 = multiplier_estimate(arm, q0)
    return q0, lam0


@jax.jit(static_argnames=("mirror", "paper_multipliers", "options"))
def _coin_batch(arm, fit, targets, mirror, paper_multipliers, options):
    q0, lam0 = warm_starts(arm, fit, targets, mirror, paper_multipliers)
    solve = jax.vmap(jax.vmap(newton_solve, (None, None, 0, 0, None)), (None, 0, 0, 0, None))
    return best_candidate(solve(arm, targets, q0, lam0, options))


def coin_solve(table: TrainingTable, targets, method: str = "coin",
               options: SolverOptions = SolverOptions()) -> Solution:
    """Solve targets of shape (T, 2) (metres, arm base frame) in one jitted call."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    targets = jnp.asarray(targets, dtype=jnp.result_type(float))
    if targets.ndim != 2 or targets.shape[1] != 2:
        raise ValueError(f"targets: expected shape (T, 2), got {targets.shape}")
    paper = method == "paper"
    fit = table.fit("paper" if paper else "piecewise")
    return _coin_batch(table.arm, fit, targets, mirror=not paper, paper_multipliers=paper,
                       options=options)


def as_numpy(solution: Solution) -> Solution:
    return Solution(*(np.asarray(x) for x in solution))
