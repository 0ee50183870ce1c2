"""The posture that maximises the smallest stability margin over every edge of the support
polygon (eq 20 over every edge), beside the paper's single-axis objective (eq 7).

The paper minimises the tilting moment about one axis; a base on a polygon tips over whichever
edge is weakest. The max-min is not smooth, its epigraph is, exactly:

    max_{q, t}  t   s.t.  FK(q) = P (eq 3),  margin_e(q) >= t for every edge e,
                          lo <= q <= hi,  y_j(q) >= floor for every joint origin j,

margin_e the margin of `support` over edge e with the arm's load (`tip_force`), and the floor
constraints optional (`floor`: the plane's height y, e.g. `support.floor`, or None). It is
solved by the primal-dual interior point of core/interior.py on x = (q, t) with every
inequality as one vector c(x) >= 0 (the joint limits as in spatial/newton.py, the margins,
the floor): the log barrier is added to the
Lagrangian L = -t - lam^T h - z^T c, and Newton on grad L = 0, h = 0, z_j c_j = mu eliminates z:

    [[H + A^T diag(z/c) A + s I, J^T], [J, 0]] [dx; dlam] = [-(grad f + J^T lam - A^T mu/c); h],

A = dc/dx, H the Hessian of L (autodiff; x has n + 1 entries), J = [dFK/dq, 0]. Inertia
correction as spatial/newton.py's (s = INERTIA_SHIFT - 2 lam_min where the reduced Hessian is
not positive definite), the same barrier update, fraction-to-boundary rule and multiplier
clipping; since c is nonlinear in q, the step is also halved until c > 0 at the new point
(`core.interior.halve_until`, as spatial/newton.py's floor rows).
Margins and t are scaled by `moment_scale` (kg m) and floor heights by the reach, so that
residuals and mu are relative, as in spatial/newton.py.

Status as `core.solution.Status`: CONVERGED where the scaled KKT error is below tol and the
Hessian of L is positive semidefinite (to STRICT_MIN) on the null space of J and of the active
constraints' gradients, NOT_MINIMUM where it has a negative eigenvalue. Semidefinite, not
definite: the max-min is often not strict. With the target straight ahead, the arm's
self-motion in its vertical plane moves no mass sideways, so a lateral edge's margin, when it
is the smallest, is constant along it (a zero eigenvalue, measured 5e-12 on the cart). A
start with a joint at or below the floor plane cannot enter the barrier and ends at 0
iterations as max_iter.
`maxmin_multistart` is the global reference (II.E): random postures, damped least-squares
projection onto the target, the epigraph solve from each, the largest converged t.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.angles import wrap_angle
from ..core.interior import (boundary_tau, clip_multipliers, fraction_to_boundary, free_joints,
                             halve_until, next_barrier)
from ..core.solution import COLD_MU0, SolverOptions, Status, all_finite, classify
from ..spatial.chain import SpatialChain
from ..spatial.newton import (INERTIA_SHIFT, SINGULAR_TOL, STRICT_MIN, floor_array,
                              into_limits, multistart_seeds, tangent_min_eig)
from ..spatial.problem import (forward_kinematics, joint_heights, moment_scale, target_reachable,
                              tilting_moment)
from .support import SupportPolygon, edge_axes

MAXMIN_OPTIONS = SolverOptions(tol=1e-10, max_iter=100, max_step=0.5, mu0=COLD_MU0)
START_GAP = 1e-2    # t starts this far (x moment_scale) below the smallest margin of the start


class MaxMinSolution(NamedTuple):
    """One task's result; every field has the batch shape in front."""

    q: jax.Array           # (..., n) joint angles, rad
    lam: jax.Array         # (..., 3) multipliers of FK(q) = P (of the scaled objective -t)
    margin: jax.Array      # (...,) the smallest margin min_e margin_e(q), kg m
    margins: jax.Array     # (..., K) every edge's margin, kg m
    status: jax.Array      # (...,) int, a `Status`
    iterations: jax.Array  # (...,)
    residual: jax.Array    # (...,) scaled KKT error


class _State(NamedTuple):
    x: jax.Array         # (n + 1,) q and t (t scaled by moment_scale)
    lam: jax.Array       # (3,)
    z: jax.Array         # (k,) multipliers of c >= 0 (0 where a bound is unset)
    mu: jax.Array        # () barrier parameter (relative)
    res: jax.Array       # () KKT error at mu = 0
    it: jax.Array
    singular: jax.Array
    active: jax.Array    # solvable task: finite input, reachable, strictly feasible start


def edge_margins(chain: SpatialChain, support: SupportPolygon, q):
    """margin_e(q) (K,), kg m: minus the moment of the chain's weights and its `tip_force`
    about every edge (`support.edge_axes`)."""
    axes = edge_axes(support)
    return -jax.vmap(lambda p, d: tilting_moment(chain, q, type(axes)(p, d)))(*axes)


def _inequalities(chain, support, floor, x):
    """c(x) (k,): [q - lo; hi - q; margins / scale - t; (y_j - floor) / reach].
    The mask of `_mask` says which entries are constraints (finite limits)."""
    q, t = x[:-1], x[-1]
    scale, reach = moment_scale(chain)
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    parts = [jnp.where(jnp.isfinite(lo), q - lo, 1.0), jnp.where(jnp.isfinite(hi), hi - q, 1.0),
             edge_margins(chain, support, q) / scale - t]
    if floor is not None:
        parts.append((joint_heights(chain, q) - floor) / reach)
    return jnp.concatenate(parts)


def _mask(chain, support, floor):
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    rest = support.vertices.shape[0] + (0 if floor is None else chain.n)
    return jnp.concatenate([jnp.isfinite(lo), jnp.isfinite(hi), jnp.ones(rest, bool)])


def _first_order(chain, support, floor, target, x, lam, z):
    """grad L (n + 1,) (without the barrier), h (3,), J (3, n + 1), c (k,) and A = dc/dx."""
    jac = jax.jacfwd(lambda x: forward_kinematics(chain, x[:-1]))(x)
    c = _inequalities(chain, support, floor, x)
    a = jax.jacfwd(lambda x: _inequalities(chain, support, floor, x))(x)
    grad = jnp.zeros_like(x).at[-1].set(-1.0) + jac.T @ lam - a.T @ z
    return grad, target - forward_kinematics(chain, x[:-1]), jac, c, a


def _hessian(chain, support, floor, x, lam, z):
    """The Hessian of L = -t + lam^T FK - z^T c (the constant lam^T P left out), (n+1, n+1)."""
    return jax.hessian(lambda x: jnp.dot(lam, forward_kinematics(chain, x[:-1]))
                       - jnp.dot(z, _inequalities(chain, support, floor, x)))(x)


def _error(grad, h, z, c, mask, mu, reach):
    comp = jnp.max(jnp.where(mask, jnp.abs(z * c - mu), 0.0))
    return jnp.maximum(jnp.maximum(jnp.max(jnp.abs(grad)), jnp.max(jnp.abs(h)) / reach), comp)


def _step(chain, support, floor, target, options, mask, st: _State) -> _State:
    """One primal-dual step (module docstring)."""
    n1 = st.x.shape[0]
    _, reach = moment_scale(chain)
    grad, h, jac, c, a = _first_order(chain, support, floor, target, st.x, st.lam, st.z)
    hess = _hessian(chain, support, floor, st.x, st.lam, st.z)
    mu = next_barrier(st.mu, _error(grad, h, st.z, c, mask, st.mu, reach), options.tol)
    sigma = jnp.where(mask, st.z / c, 0.0)
    w = hess + a.T @ (sigma[:, None] * a)
    g = grad + a.T @ jnp.where(mask, st.z - mu / c, 0.0)
    lam_min = tangent_min_eig(jac, w)
    shift = jnp.where(lam_min > 0, 0.0, INERTIA_SHIFT - 2.0 * lam_min)
    kkt = jnp.block([[w + shift * jnp.eye(n1), jac.T], [jac, jnp.zeros((3, 3))]])
    sol = jnp.linalg.solve(kkt, jnp.concatenate([-g, h]))
    dx, dlam = sol[:n1], sol[n1:]
    sv = jnp.linalg.svd(jac, compute_uv=False)  # J lost rank (as spatial/newton.py's test)
    singular = (sv[-1] <= SINGULAR_TOL * sv[0]) | ~all_finite(dx, dlam)
    dx, dlam = jnp.where(singular, 0.0, dx), jnp.where(singular, 0.0, dlam)
    a_dx = a @ dx
    dz = jnp.where(mask, mu / c - st.z - sigma * a_dx, 0.0)
    tau = boundary_tau(mu)
    alpha = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dx[:-1])),
                                                          jnp.finfo(dx.dtype).tiny))
    alpha = jnp.minimum(alpha, fraction_to_boundary(jnp.where(mask, c, 1.0),
                                                    jnp.where(mask, a_dx, 0.0), tau))

    def inside(alpha):
        c_new = _inequalities(chain, support, floor, st.x + alpha * dx)
        return jnp.all(jnp.where(mask, c_new > 0, True))

    alpha = halve_until(alpha, inside)
    ok = inside(alpha)
    alpha_z = fraction_to_boundary(jnp.where(mask, st.z, 1.0), dz, tau)
    x, lam = st.x + alpha * dx, st.lam + alpha * dlam
    z_new = clip_multipliers(st.z + alpha_z * dz, mu, jnp.where(
        mask, _inequalities(chain, support, floor, x), 1.0), mask)
    grad, h, _, c, _ = _first_order(chain, support, floor, target, x, lam, z_new)
    new = _State(x, lam, z_new, mu, _error(grad, h, z_new, c, mask, 0.0, reach), st.it + 1,
                 singular, st.active)
    usable = ok & all_finite(new.x, new.lam, new.z, new.res)
    return jax.tree_util.tree_map(lambda u, v: jnp.where(usable, u, v), new,
                                  st._replace(it=st.it + 1, singular=jnp.asarray(True)))


def _second_order(chain, support, floor, target, st, mask):
    """Second-order test: the Hessian of L positive semidefinite (eigenvalues >= -STRICT_MIN)
    on the null space of J and of the active constraints' gradients (active: z_j > c_j)."""
    _, _, jac, c, a = _first_order(chain, support, floor, target, st.x, st.lam, st.z)
    hess = _hessian(chain, support, floor, st.x, st.lam, st.z)
    active = mask & (st.z > c)
    rows = jnp.concatenate([jac, jnp.where(active[:, None], a, 0.0)])
    return tangent_min_eig(rows, hess) >= -STRICT_MIN


def maxmin_solve(chain: SpatialChain, support: SupportPolygon, target, q0,
                 options: SolverOptions = MAXMIN_OPTIONS,
                 floor: float | None = None) -> MaxMinSolution:
    """One task (target (3,), start q0 (n,)) in one lax.while_loop; vmappable and jittable
    (options static). q0 is moved strictly inside the joint limits first; `floor` (a height
    y, m) keeps every joint origin above that plane (module docstring)."""
    scale, reach = moment_scale(chain)
    mask = _mask(chain, support, floor)
    finite = all_finite(target, q0)
    q = into_limits(chain, jnp.where(finite, q0, 0.0), options.margin)
    target = jnp.where(finite, target, 0.0)
    x = jnp.concatenate([q, (jnp.min(edge_margins(chain, support, q)) / scale - START_GAP)[None]])
    c = _inequalities(chain, support, floor, x)
    feasible = jnp.all(jnp.where(mask, c > 0, True))
    mu = jnp.asarray(options.mu0, q.dtype)
    z = jnp.where(mask & feasible, mu / c, 0.0)  # on the central path
    _, _, jac, _, a = _first_order(chain, support, floor, target, x, jnp.zeros(3, q.dtype), z)
    # least-squares lam for grad L = 0 on q's rows: J^T lam = (A^T z)_q
    jac_q = jac[:, :-1]
    lam = jnp.linalg.solve(jac_q @ jac_q.T + 1e-14 * jnp.eye(3), jac_q @ (a.T @ z)[:-1])
    grad, h, _, c, _ = _first_order(chain, support, floor, target, x, lam, z)
    st = _State(x, lam, z, mu, _error(grad, h, z, c, mask, 0.0, reach), jnp.asarray(0),
                jnp.asarray(False), finite & target_reachable(chain, target) & feasible)
    st = jax.lax.while_loop(
        lambda s: s.active & (s.res > options.tol) & (s.it < options.max_iter) & ~s.singular,
        lambda s: _step(chain, support, floor, target, options, mask, s), st)
    minimum = _second_order(chain, support, floor, target, st, mask)
    status = classify(finite, target_reachable(chain, target),
                      jnp.isfinite(st.res) & all_finite(st.x), st.singular,
                      st.active & (st.res <= options.tol), minimum)
    q = st.x[:-1]
    margins = edge_margins(chain, support, q)
    q = jnp.where(free_joints(chain.joint_limits), wrap_angle(q), q)
    return MaxMinSolution(q, st.lam, jnp.min(margins), margins, status, st.it, st.res)


def best_maxmin(solutions: MaxMinSolution) -> MaxMinSolution:
    """The converged candidate (leading axis) with the largest smallest margin; with none
    converged the first (its status says why)."""
    ok = solutions.status == Status.CONVERGED
    i = jnp.argmax(jnp.where(ok, solutions.margin, -jnp.inf))
    i = jnp.where(jnp.any(ok), i, 0)
    return jax.tree_util.tree_map(lambda v: v[i], solutions)


@jax.jit(static_argnames=("n_seeds", "options"))
def _multistart(chain, support, targets, key, n_seeds, options, floor):
    def one(target):
        q0 = multistart_seeds(chain, target, key, n_seeds)
        sols = jax.vmap(maxmin_solve, (None, None, None, 0, None, None))(
            chain, support, target, q0, options, floor)
        return best_maxmin(sols)
    return jax.vmap(one)(targets)


def maxmin_multistart(chain: SpatialChain, support: SupportPolygon, targets, *,
                      n_seeds: int = 64, seed: int = 0, options: SolverOptions = MAXMIN_OPTIONS,
                      floor: float | None = None) -> MaxMinSolution:
    """Global reference for targets (T, 3): `maxmin_solve` from n_seeds random postures
    projected onto each target (spatial/newton.py's multistart seeds), the largest converged
    smallest margin per target."""
    targets = jnp.asarray(targets, dtype=jnp.result_type(float))
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets: expected shape (T, 3), got {targets.shape}")
    if n_seeds < 1:
        raise ValueError(f"n_seeds: need at least 1, got {n_seeds}")
    floor = floor_array(floor, targets.dtype)
    return _multistart(chain, support, targets, jax.random.PRNGKey(seed), n_seeds, options,
                       floor)
