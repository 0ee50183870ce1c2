"""Differentiable optima: derivatives of q*, lam*, eta* by the implicit function theorem.

At a converged strict minimum the KKT conditions F(z; theta) = [grad_q L; h] = 0 (eq 7) hold
with z = (q, lam) and theta = (target, arm). The KKT matrix F_z = [[H, J^T], [-J, 0]] is
nonsingular there (reduced Hessian positive definite, J of full rank), so z*(theta) is smooth
and dz* = -F_z^-1 F_theta dtheta. `kkt_root` carries that rule as a `jax.custom_jvp`: the
Newton iterations are never differentiated, forward mode (jacfwd, jvp) and reverse mode
(grad, vjp: JAX transposes the linear tangent map) both work, and so do jit and vmap.
eta* = eta(q*(theta); arm) is then differentiated by plain autodiff, so its direct dependence
on the arm is included.

Joint limits (`coin_jax.limits`): at a limited optimum grad_q L = G^T nu != 0 (nu >= 0 the
multipliers of c = G q - b >= 0), so the rule above does not apply. With the active set A held
fixed, the optimum is a root of the augmented KKT system (eq 7 with the active limits as
equalities)
    [grad_q L - G^T nu; h; c_A; nu_I] = 0      (I: the inactive and unset bounds),
and `limited_kkt_root` differentiates that one by the same IFT: the active joint angles
(D q)_A move only with their bounds, and q otherwise along the tangent space of h and of the
active limits. The envelope theorem still holds, d eta*/d theta = d(L - nu^T c)/d theta, so
d eta*/d target = -lam*, and d eta*/d bound_j is the bound's multiplier (+nu_j for a lower,
-nu_j for an upper bound); derivatives in `arm.joint_limits` come out too.

The derivatives are those of the local minimum the solver returned: valid where
status == CONVERGED, and one-sided at radii where the global optimum changes family
(docs/design.md, fact 2), where eta* is continuous but not differentiable. With limits they also
hold the active set fixed, so they need strict complementarity (nu_A > 0). The active set
changes only through a weakly active limit (on its bound with nu_j = 0): there q* has a kink
(the derivatives are those of the side whose active set the solver reported; `limits` calls a
limit active when nu_j / moment_scale > c_j, so a nearly weakly active limit may fall on either
side), while eta* stays continuously differentiable (its nu_j = 0 term vanishes). More active
limits than n - 2, or rows of [J; G_A] otherwise dependent, make the augmented matrix singular
(NaN derivatives).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.solution import Solution, SolverOptions
from .arm import PlanarArm
from .coin import DEFAULT_CANDIDATES, candidate_starts
from .limits import active_limits, bounds
from .moment import tilting_moment
from .multistart import solve_candidates
from .newton import newton_solve
from .problem import constraint, lagrangian
from .training import TrainingTable


def kkt_function(q, lam, target, arm: PlanarArm):
    """F(q, lam; target, arm) = [dL/dq; h], shape (n + 2,), for one task."""
    return jnp.concatenate([jax.grad(lagrangian, 1)(arm, q, lam, target),
                            constraint(arm, q, target)])


def limited_kkt_function(q, lam, nu, target, arm: PlanarArm, active):
    """[dL/dq - G^T nu; h; c_A; nu_I], shape (3n + 2,): the KKT system of the limited problem
    with the active set `active` (2n,) fixed (the bound order of `limits.bounds`)."""
    g_mat, b, mask = bounds(arm)
    stationarity = jax.grad(lagrangian, 1)(arm, q, lam, target) - g_mat.T @ nu
    return jnp.concatenate([stationarity, constraint(arm, q, target),
                            jnp.where(active & mask, g_mat @ q - b, nu)])


def _implicit_tangent(fun, x, params, d_params):
    """IFT: the tangent dx = -F_x^-1 F_theta dtheta of the root x(theta) of fun(x, *theta)."""
    _, f_theta = jax.jvp(lambda *p: fun(x, *p), params, d_params)
    return -jnp.linalg.solve(jax.jacobian(fun)(x, *params), f_theta)


@jax.custom_jvp
def kkt_root(q, lam, target, arm: PlanarArm):
    """(q, lam), a KKT point for (target, arm) found by any solver, as a function of
    (target, arm) with the implicit-function derivatives. The tangents of q and lam
    themselves are ignored (they are the solver's output, not inputs)."""
    return q, lam


@kkt_root.defjvp
def _kkt_root_jvp(primals, tangents):
    q, lam, target, arm = primals
    n = q.shape[-1]
    dz = _implicit_tangent(lambda z, t, a: kkt_function(z[:n], z[n:], t, a),
                           jnp.concatenate([q, lam]), (target, arm), tangents[2:])
    return (q, lam), (dz[:n], dz[n:])


@jax.custom_jvp
def limited_kkt_root(q, lam, target, arm: PlanarArm, active):
    """`kkt_root` for a KKT point of the limited problem whose active limits are `active`
    (n, 2) [lower, upper] per joint, as `newton_solve_limited` reports them."""
    return q, lam


@limited_kkt_root.defjvp
def _limited_kkt_root_jvp(primals, tangents):
    q, lam, target, arm, active = primals
    n = q.shape[-1]
    rows = active.T.reshape(-1)  # (n, 2) -> (2n,) in the order of bounds: lower, then upper

    def fun(x, t, a):
        return limited_kkt_function(x[:n], x[n:n + 2], x[n + 2:], t, a, rows)

    # F is linear in nu with the constant matrix -G^T, so F_x and F_theta do not depend on
    # nu: evaluate them at nu = 0 instead of recovering nu* from the stationarity rows
    x = jnp.concatenate([q, lam, jnp.zeros(2 * n, q.dtype)])
    dx = _implicit_tangent(fun, x, (target, arm), tangents[2:4])
    return (q, lam), (dx[:n], dx[n:n + 2])


def implicit_solution(arm: PlanarArm, target, solution: Solution, active=None) -> Solution:
    """`solution` (one task) with q, lam and eta differentiable in `target` and `arm`.

    Use it on a solution from any solver (coin_solve, multistart_solve, newton_solve) that
    was computed for these values of (target, arm); vmap it for batches. Within joint limits
    the active limits (`active`, (n, 2); default `limits.active_limits` of the solution) join
    the KKT system (module docstring), and `arm.joint_limits` is differentiable too.
    """
    stop = jax.lax.stop_gradient
    q, lam = stop(solution.q), stop(solution.lam)
    if arm.has_limits:
        active = active_limits(stop(arm), q) if active is None else jnp.asarray(active, bool)
        q, lam = limited_kkt_root(q, lam, target, arm, active)
    else:
        q, lam = kkt_root(q, lam, target, arm)
    return solution._replace(q=q, lam=lam, eta=tilting_moment(arm, q))


def solve_differentiable(arm: PlanarArm, target, q0, lam0,
                         options: SolverOptions = SolverOptions()) -> Solution:
    """`newton_solve` whose q, lam and eta are differentiable in `target` and `arm` (joint
    limits included, with the active set held fixed)."""
    stop = jax.lax.stop_gradient
    return implicit_solution(arm, target, newton_solve(stop(arm), stop(target), q0, lam0, options))


def coin_solve_differentiable(table: TrainingTable, targets, arm: PlanarArm | None = None,
                              options: SolverOptions = SolverOptions(),
                              n_candidates: int = DEFAULT_CANDIDATES) -> Solution:
    """COIN for targets (T, 2), differentiable in `targets` and `arm` (default table.arm).

    The warm starts come from `table`; with an arm near (not equal to) the table's, Newton
    still converges from them, to the local minimum of the new arm nearest the start, which
    is what design optimisation by small steps needs. Jittable; respects joint limits.
    """
    arm = table.arm if arm is None else arm
    stop = jax.lax.stop_gradient
    q0, lam0 = candidate_starts(table, stop(targets), n_candidates)
    best = solve_candidates(stop(arm), stop(targets), q0, lam0, options)
    return jax.vmap(implicit_solution, (None, 0, 0))(arm, targets, best)
