"""What every solver returns and takes: `Status`, `Solution` and `SolverOptions`.

Failures inside jitted code are data, never exceptions: every task gets a status, its
iteration count and its scaled KKT residual, and one failing task never changes the others.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp


class Status(enum.IntEnum):
    """Per-task outcome of a solve."""

    CONVERGED = 0     # KKT residual below tol at a local minimum (strict, or flat: docs)
    MAX_ITER = 1      # iteration cap reached first
    SINGULAR = 2      # the KKT matrix could not be solved (e.g. arm fully stretched)
    NONFINITE = 3     # NaN/inf in the target or the iterates
    NOT_MINIMUM = 4   # KKT point with a direction of negative curvature (saddle, maximum)
    UNREACHABLE = 5   # target decidably outside the workspace

    @property
    def label(self) -> str:
        return self.name.lower()


STATUS_LABELS = tuple(s.label for s in Status)


class Solution(NamedTuple):
    """Result of a solve; every field has the batch shape of the tasks in front."""

    q: jax.Array            # (..., n) angles, rad: absolute link angles (planar), joint angles (spatial)
    lam: jax.Array          # (..., m) Lagrange multipliers (m = 2 planar, 3 spatial)
    eta: jax.Array          # (...,) tilting moment at q, kg m
    status: jax.Array       # (...,) int, a `Status`
    iterations: jax.Array   # (...,) Newton iterations taken
    residual: jax.Array     # (...,) scaled KKT residual at q


# the interior point's initial barrier (x moment_scale) from a warm start and from a random
# one. On the Franka Panda's atlas (two sets of 1,000 random targets, a 512-seed reference)
# COIN's answers took 9.8 -> 7.7 iterations from WARM_MU0 instead of COLD_MU0 and reached the
# reference on as many targets or more (docs/limits.md)
WARM_MU0, COLD_MU0 = 1e-6, 1e-2


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Newton settings (static: hashable, part of the compiled function's identity).

    tol: scaled KKT residual at which a task has converged (see each kind's `kkt_residual`).
    max_iter: iteration cap per task.
    max_step: largest change of any angle in one step, rad; longer steps are scaled down (a
        plain safeguard: near a solution the full Newton step is always taken).
    inertia_correction: when the KKT matrix has the wrong inertia (the quadratic model is not
        convex on the constraint's tangent space, e.g. near a saddle), modify the Hessian so
        that the step descends; near a strict minimum the inertia is right and the exact
        Newton step is taken. Plain Newton (False) is the paper's method and converges to any
        KKT point, saddles included (docs/design.md); `coin_solve(method="paper")` uses it.
    mu0, margin: the interior point used wherever an arm has joint limits (or a spatial one
        a floor): the initial barrier parameter (relative to the moment scale) and how far
        starts are moved inside their limits (at least min(margin, (hi - lo) / 4) rad).
        A COIN warm start, a trained optimum of a target nearby, begins near the end of the
        central path, so the barrier starts small there (WARM_MU0, the default); starts
        far from it (the multistart's random seeds) begin at COLD_MU0, in their options.
        Newton from a start of your own that is not near an optimum: mu0=COLD_MU0.
    barrier_max_iter: the planar interior point's iteration cap (the barrier path needs more
        steps than plain Newton: planar4 within +-2.2 rad converges on 97.8 % of 1,000
        targets in 30 iterations, 99.5 % in 80); the spatial one uses max_iter.
    """

    tol: float = 1e-10
    max_iter: int = 30
    max_step: float = 0.5
    inertia_correction: bool = True
    mu0: float = WARM_MU0
    margin: float = 1e-2
    barrier_max_iter: int = 80


MULTISTART_OPTIONS = SolverOptions(tol=1e-10, max_iter=60, max_step=0.5, mu0=COLD_MU0)


def classify(valid_input, reachable, finite_iterate, singular, converged, minimum):
    """A task's `Status` from its flags (jittable), in order of precedence: non-finite input,
    unreachable target, non-finite iterate, singular step, a KKT point that is not a minimum
    (`minimum` False: a direction of negative curvature), converged, else the iteration cap."""
    return jnp.select(
        [~valid_input, ~reachable, ~finite_iterate, singular, converged & ~minimum, converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)


def all_finite(*arrays):
    """True where every entry of every array is finite (one task's inputs)."""
    ok = True
    for a in arrays:
        ok = ok & jnp.all(jnp.isfinite(a))
    return ok
