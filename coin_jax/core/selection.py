"""Choosing among candidate solutions of one task, and grading against a reference."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .solution import Solution, Status

REFERENCE_TOL = 1e-6  # kg m: an answer this close to the reference's eta has reached it


def best_of(solutions: Solution) -> Solution:
    """The lowest-eta converged minimum among the leading-axis candidates of one task; with
    no converged candidate the first one (its status says why)."""
    ok = solutions.status == Status.CONVERGED
    i = jnp.argmin(jnp.where(ok, solutions.eta, jnp.inf))
    i = jnp.where(jnp.any(ok), i, 0)
    return jax.tree_util.tree_map(lambda x: x[i], solutions)


def best_candidate(solutions: Solution) -> Solution:
    """`best_of` per task over axis 1 of a (tasks, candidates, ...) batch of solutions."""
    return jax.vmap(best_of)(solutions)


def second_best(solutions: Solution, tol: float = REFERENCE_TOL):
    """The lowest-eta converged minimum among the leading-axis candidates of one task whose
    eta is above the best's (`best_of`) by more than tol kg m: the best of another family of
    optima. Returns (solution, found); where none is, `best_of`'s."""
    ok = solutions.status == Status.CONVERGED
    best = jnp.min(jnp.where(ok, solutions.eta, jnp.inf))
    other = ok & (solutions.eta > best + tol)
    i = jnp.argmin(jnp.where(other, solutions.eta, jnp.inf))
    found = jnp.any(other)
    return jax.tree_util.tree_map(lambda x, b: jnp.where(found, x[i], b), solutions,
                                  best_of(solutions)), found


def reaches_reference(solution: Solution, reference: Solution, tol: float = REFERENCE_TOL,
                      where=None):
    """Per task: converged, and eta no worse than the reference's by more than tol (kg m).

    The global-optimality criterion of the tests, demo, audit and benchmarks. A reference
    that did not converge on a task grades nothing there: that is a ValueError, unless the
    task is left out by `where` (a boolean mask of the tasks to grade; the others are False).
    """
    graded = np.ones(np.shape(reference.status), bool) if where is None else np.asarray(where)
    failed = graded & (np.asarray(reference.status) != Status.CONVERGED)
    if np.any(failed):
        bad = np.flatnonzero(failed)
        raise ValueError(f"reference did not converge on {bad.size} graded task(s) (first: "
                         f"{bad[:5].tolist()}); grade only the tasks where it did")
    return graded & (np.asarray(solution.status) == Status.CONVERGED) & \
        (np.asarray(solution.eta) <= np.asarray(reference.eta) + tol)
