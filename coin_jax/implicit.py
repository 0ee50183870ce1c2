"""Differentiable optima: derivatives of q*, lam*, eta* by the implicit function theorem.

At a converged strict minimum the KKT conditions F(z; theta) = [grad_q L; h] = 0 (eq 7) hold
with z = (q, lam) and theta = (target, arm). The KKT matrix F_z = [[H, J^T], [-J, 0]] is
nonsingular there (reduced Hessian positive definite, J of full rank), so z*(theta) is smooth
and dz* = -F_z^-1 F_theta dtheta. `kkt_root` carries that rule as a `jax.custom_jvp`: the
Newton iterations are never differentiated, forward mode (jacfwd, jvp) and reverse mode
(grad, vjp: JAX transposes the linear tangent map) both work, and so do jit and vmap.
eta* = eta(q*(theta); arm) is then differentiated by plain autodiff, so its direct dependence
on the arm is included.

The derivatives are those of the local minimum the solver returned: valid where
status == CONVERGED, and one-sided at radii where the global optimum changes family
(DESIGN.md fact 2), where eta* is continuous but not differentiable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .arm import PlanarArm
from .coin import DEFAULT_CANDIDATES, candidate_starts
from .moment import tilting_moment
from .multistart import solve_candidates
from .newton import Solution, SolverOptions, newton_solve
from .problem import constraint, lagrangian
from .training import TrainingTable


def kkt_function(q, lam, target, arm: PlanarArm):
    """F(q, lam; target, arm) = [dL/dq; h], shape (n + 2,), for one task."""
    return jnp.concatenate([jax.grad(lagrangian, 1)(arm, q, lam, target),
                            constraint(arm, q, target)])


@jax.custom_jvp
def kkt_root(q, lam, target, arm: PlanarArm):
    """(q, lam), a KKT point for (target, arm) found by any solver, as a function of
    (target, arm) with the implicit-function derivatives. The tangents of q and lam
    themselves are ignored (they are the solver's output, not inputs)."""
    return q, lam


@kkt_root.defjvp
def _kkt_root_jvp(primals, tangents):
    q, lam, target, arm = primals
    _, _, d_target, d_arm = tangents
    n = q.shape[-1]
    f_q, f_lam = jax.jacobian(kkt_function, (0, 1))(q, lam, target, arm)
    _, f_theta = jax.jvp(lambda t, a: kkt_function(q, lam, t, a), (target, arm),
                         (d_target, d_arm))
    dz = -jnp.linalg.solve(jnp.concatenate([f_q, f_lam], 1), f_theta)
    return (q, lam), (dz[:n], dz[n:])


def implicit_solution(arm: PlanarArm, target, solution: Solution) -> Solution:
    """`solution` (one task) with q, lam and eta differentiable in `target` and `arm`.

    Use it on a solution from any solver (coin_solve, multistart_solve, newton_solve) that
    was computed for these values of (target, arm); vmap it for batches.
    """
    q, lam = kkt_root(jax.lax.stop_gradient(solution.q), jax.lax.stop_gradient(solution.lam),
                      target, arm)
    return solution._replace(q=q, lam=lam, eta=tilting_moment(arm, q))


def solve_differentiable(arm: PlanarArm, target, q0, lam0,
                         options: SolverOptions = SolverOptions()) -> Solution:
    """`newton_solve` whose q, lam and eta are differentiable in `target` and `arm`."""
    stop = jax.lax.stop_gradient
    return implicit_solution(arm, target, newton_solve(stop(arm), stop(target), q0, lam0, options))


def coin_solve_differentiable(table: TrainingTable, targets, arm: PlanarArm | None = None,
                              options: SolverOptions = SolverOptions(),
                              n_candidates: int = DEFAULT_CANDIDATES) -> Solution:
    """COIN for targets (T, 2), differentiable in `targets` and `arm` (default table.arm).

    The warm starts come from `table`; with an arm near (not equal to) the table's, Newton
    still converges from them, to the local minimum of the new arm nearest the start, which
    is what design optimisation by small steps needs. Jittable.
    """
    arm = table.arm if arm is None else arm
    stop = jax.lax.stop_gradient
    q0, lam0 = candidate_starts(table, stop(targets), n_candidates)
    best = solve_candidates(stop(arm), stop(targets), q0, lam0, options)
    return jax.vmap(implicit_solution, (None, 0, 0))(arm, targets, best)
