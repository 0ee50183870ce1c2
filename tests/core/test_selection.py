"""Choosing among a task's candidate solutions."""

import numpy as np

from coin_jax.core.selection import best_of, second_best
from coin_jax.core.solution import Solution, Status


def _candidates(eta, status):
    count = len(eta)
    return Solution(q=np.arange(count, dtype=float)[:, None], lam=np.zeros((count, 2)),
                    eta=np.asarray(eta, float), status=np.asarray(status),
                    iterations=np.ones(count, int), residual=np.zeros(count))


def test_second_best_is_the_lowest_converged_minimum_of_another_eta():
    ok, no = Status.CONVERGED, Status.MAX_ITER
    # the best (1.0) twice, once within the tolerance; a lower eta that did not converge
    cands = _candidates([3.0, 1.0, 1.0 + 1e-9, 2.0, 0.5], [ok, ok, ok, ok, no])
    assert float(best_of(cands).eta) == 1.0
    second, found = second_best(cands, tol=1e-6)
    assert bool(found) and float(second.eta) == 2.0 and float(second.q[0]) == 3.0


def test_without_another_family_second_best_is_the_best():
    ok, no = Status.CONVERGED, Status.NOT_MINIMUM
    cands = _candidates([1.0, 1.0 + 1e-9, 0.2], [ok, ok, no])
    second, found = second_best(cands, tol=1e-6)
    assert not bool(found) and float(second.eta) == 1.0 and float(second.q[0]) == 0.0
    none, found = second_best(_candidates([1.0, 2.0], [no, no]))
    assert not bool(found) and float(none.q[0]) == 0.0  # best_of's: the first candidate
