"""Newton iterations on the KKT system of eq 7, in one `lax.while_loop` per task.

F(q, lam) = [grad_q L; h] = 0 with Jacobian [[D, J^T], [-J, 0]], D = diag(d2L/dq2), J = dFK/dq.
Because D is diagonal the step needs only a 2x2 Schur complement (DESIGN.md fact 6):
    S dlam = -(h + J D^-1 g),  dq = -D^-1 (g + J^T dlam),  S = J D^-1 J^T.
Failures are data (`Status`), never exceptions: the function is safe under jit and vmap.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .arm import PlanarArm
from .kinematics import wrap_angle
from .moment import moment_coefficients, tilting_moment
from .problem import constraint, kkt_residual, lagrangian_derivatives, reduced_hessian_is_pd


class Status(enum.IntEnum):
    """Per-task outcome of a solve."""

    CONVERGED = 0     # KKT residual below tol at a strict local minimum
    MAX_ITER = 1      # iteration cap reached first
    SINGULAR = 2      # the KKT matrix could not be solved (e.g. arm fully stretched)
    NONFINITE = 3     # NaN/inf in the target or the iterates
    NOT_MINIMUM = 4   # KKT point whose reduced Hessian is not positive definite (saddle, max)
    UNREACHABLE = 5   # target outside the annulus r_min <= |P| <= r_max

    @property
    def label(self) -> str:
        return self.name.lower()


STATUS_LABELS = tuple(s.label for s in Status)


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Newton settings (static: hashable, part of the compiled function's identity).

    tol: scaled KKT residual at which a task has converged (see `problem.kkt_residual`).
    max_iter: iteration cap per task.
    max_step: largest change of any link angle in one step, rad; longer steps are scaled
        down (a plain safeguard: near a solution the full Newton step is always taken).
    """

    tol: float = 1e-10
    max_iter: int = 30
    max_step: float = 0.5


class Solution(NamedTuple):
    """Result of a solve; every field has the batch shape of the tasks in front."""

    q: jax.Array            # (..., n) absolute link angles, rad
    lam: jax.Array          # (..., 2) Lagrange multipliers
    eta: jax.Array          # (...,) tilting moment at q, kg m
    status: jax.Array       # (...,) int, a `Status`
    iterations: jax.Array   # (...,) Newton iterations taken
    residual: jax.Array     # (...,) scaled KKT residual at q


def target_reachable(arm: PlanarArm, target):
    """|P| inside the arm's closed annulus (with a round-off margin)."""
    lengths = arm.link_lengths
    r = jnp.linalg.norm(target, axis=-1)
    r_max = jnp.sum(lengths, -1)
    r_min = jnp.maximum(0.0, 2 * jnp.max(lengths, -1) - r_max)
    return (r <= r_max * (1 + 1e-12)) & (r >= r_min * (1 - 1e-12))


def newton_solve(arm: PlanarArm, target, q0, lam0, options: SolverOptions = SolverOptions()):
    """Solve one task from the start (q0, lam0). vmap it for batches of tasks or arms."""
    lengths = arm.link_lengths
    d_floor = 1e-12 * jnp.sum(moment_coefficients(arm))

    def step(q, lam):
        c, s = jnp.cos(q), jnp.sin(q)
        grad, d = lagrangian_derivatives(arm, c, s, lam)
        h = constraint(arm, q, target)
        d = jnp.where(jnp.abs(d) < d_floor, jnp.where(d < 0, -d_floor, d_floor), d)
        jx, jy = -lengths * s, lengths * c
        sxx, sxy, syy = jnp.sum(jx * jx / d), jnp.sum(jx * jy / d), jnp.sum(jy * jy / d)
        rx = -(h[0] + jnp.sum(jx * grad / d))
        ry = -(h[1] + jnp.sum(jy * grad / d))
        det = sxx * syy - sxy ** 2
        singular = jnp.abs(det) <= 1e-15 * (jnp.abs(sxx) + jnp.abs(syy)) ** 2
        det = jnp.where(singular, 1.0, det)
        dlam = jnp.stack([syy * rx - sxy * ry, sxx * ry - sxy * rx]) / det
        dq = -(grad + jx * dlam[0] + jy * dlam[1]) / d
        scale = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)), 1e-300))
        scale = jnp.where(singular, 0.0, scale)  # keep the last iterate on a singular step
        return q + scale * dq, lam + scale * dlam, singular

    reachable = target_reachable(arm, target)
    finite = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) & jnp.all(jnp.isfinite(lam0))
    solvable = reachable & finite

    def running(state):
        q, lam, it, res, singular = state
        return solvable & (res > options.tol) & (it < options.max_iter) & ~singular \
            & jnp.isfinite(res)

    def body(state):
        q, lam, it, _, _ = state
        q, lam, singular = step(q, lam)
        return q, lam, it + 1, kkt_residual(arm, q, lam, target), singular

    q, lam, it, res, singular = jax.lax.while_loop(
        running, body, (q0, lam0, jnp.asarray(0), kkt_residual(arm, q0, lam0, target),
                        jnp.asarray(False)))

    converged = res <= options.tol
    status = jnp.select(
        [~finite, ~reachable, ~jnp.isfinite(res) | ~jnp.all(jnp.isfinite(q)), singular,
         converged & ~reduced_hessian_is_pd(arm, q, lam), converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)
    return Solution(wrap_angle(q), lam, tilting_moment(arm, q), status, it, res)
