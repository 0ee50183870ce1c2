"""The fallback's second pass: a small multistart on the compacted batch of the tasks whose
warm starts all failed, and a record of which pass produced each answer."""

from __future__ import annotations

import enum

import numpy as np

from .solution import Solution, Status

FALLBACK_SEEDS = 64  # multistart seeds per failed task in the second pass


class SolvePath(enum.IntEnum):
    """Which pass produced a task's answer in `solve_with_fallback`."""

    WARM_START = 0  # the batched COIN solve
    FALLBACK = 1    # the multistart second pass


def retry_failures(sol: Solution, targets, search) -> np.ndarray:
    """`search` (targets (R, d) -> Solution, a multistart) on the compacted batch of the tasks
    of `sol` that did not converge, except the unreachable and non-finite ones; its converged
    answers replace theirs in `sol` (NumPy, in place). Returns the `SolvePath` of every task."""
    retry = np.flatnonzero((sol.status != Status.CONVERGED) & (sol.status != Status.UNREACHABLE)
                           & np.all(np.isfinite(targets), axis=1))
    path = np.full(len(targets), SolvePath.WARM_START, dtype=np.int8)
    if retry.size:
        second = as_numpy(search(targets[retry]))
        keep = second.status == Status.CONVERGED
        for merged, found in zip(sol, second):
            merged[retry[keep]] = found[keep]
        path[retry[keep]] = SolvePath.FALLBACK
    return path


def as_numpy(solution: Solution) -> Solution:
    """Writable NumPy copies of every field."""
    return Solution(*(np.array(x) for x in solution))
