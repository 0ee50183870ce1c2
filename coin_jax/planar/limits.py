"""Joint limits lo_i <= theta_i <= hi_i on the relative angles by interior point.

The problem is eq 3 with inequalities: min eta(q) s.t. h(q) = 0 and c(q) = G q - b >= 0, where
c stacks theta - lo and hi - theta (theta = D q, D the difference matrix: limits are on
theta, q is absolute). Unset (infinite) bounds are masked out.

Method: the primal-dual interior point of `core.interior`. The log barrier
-mu sum log c_j is added to L of eq 7; Newton on the perturbed KKT conditions
    grad eta + J^T lam - G^T z = 0,   h = 0,   z_j c_j = mu
eliminates the bound multipliers z and solves, per iteration,
    [[W, J^T], [J, 0]] [dq; dlam] = [-(grad L - G^T mu/c); h],   W = H + G^T diag(z/c) G,
where H is the diagonal Hessian of eq 7 and G^T diag(z/c) G is tridiagonal (neighbouring links
share a joint). W is tridiagonal, so newton.py's 2x2 Schur complement still applies, with
an O(n) LDL^T of W in place of 1/D: no dense factorisation and no LAPACK call in the loop,
and the pivots of W give the inertia test (Haynsworth, as newton.py). Steps keep
c > 0 and z > 0 by the fraction-to-boundary rule; mu falls superlinearly (mu <- min(0.2 mu,
mu^1.5)) each time the barrier subproblem is solved to 10 mu. When the KKT matrix has the wrong
inertia (the model is not convex on the tangent space of h), H is replaced by |H| in W, as
newton.py replaces D by |D|. Steps are capped at `max_step` as in newton.py; there is no
merit line search (the multistart and the several COIN candidates supply the globalisation,
and the status certifies each answer), so with no finite limit the iteration is newton.py's
and reaches the same points. A start from which the limits block the target (or a target
that no posture within the limits reaches) ends as max_iter, or nonfinite when the
multipliers diverge.

A task has CONVERGED when the KKT conditions of the inequality-constrained problem (the
stationarity and h of `problem.kkt_residual`, and complementarity max z_j c_j / moment_scale)
are met to `tol`, and the reduced Hessian on the tangent space of h and the active limits is
positive definite (a strict local minimum). A limit is active when its scaled multiplier
exceeds its slack, z_j / moment_scale > c_j. `newton.kernel` uses this loop for every arm
with a finite limit (`PlanarArm.has_limits`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.angles import wrap_angle
from ..core.batching import Kernel
from ..core.interior import (ACTIVE_TOL, active_in_limits, boundary_tau, clip_multipliers,
                             fraction_to_boundary, into_box, next_barrier)
from ..core.solution import Solution, SolverOptions, all_finite, classify
from .arm import PlanarArm
from .kinematics import absolute_to_relative
from .moment import moment_coefficients
from .problem import (CURVATURE_FLOOR, kkt_inertia_is_correct, lagrangian_derivatives,
                      moment_scale, target_reachable)


def _difference_matrix(n: int, dtype):
    """theta = D q (theta_1 = q_1, theta_i = q_i - q_{i-1})."""
    return jnp.eye(n, dtype=dtype) - jnp.eye(n, k=-1, dtype=dtype)


def bounds(arm: PlanarArm):
    """G (2n, n), b (2n,) and the finite mask (2n,) of c = G q - b >= 0."""
    n = arm.n
    lo, hi = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    d = _difference_matrix(n, lo.dtype)
    mask = jnp.concatenate([jnp.isfinite(lo), jnp.isfinite(hi)])
    b = jnp.where(mask, jnp.concatenate([lo, -hi]), 0.0)
    return jnp.concatenate([d, -d]), b, mask


def project_into_limits(arm: PlanarArm, q, margin: float = SolverOptions.margin):
    """Absolute angles (..., n) whose joint angles lie strictly inside the limits
    (`core.interior.into_box`); joints with no limit at all are wrapped to [-pi, pi)."""
    lo, hi = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    return jnp.cumsum(into_box(absolute_to_relative(q), lo, hi, margin), -1)


def active_limits(arm: PlanarArm, q, tol: float = ACTIVE_TOL):
    """Which limits a solution q (..., n) (absolute angles, as the solvers return them) meets:
    (..., n, 2) bool, [lower, upper] per joint as `arm.joint_limits`, where a finite bound lies
    within tol rad of the joint angle. A converged interior point has z_j c_j <= tol *
    moment_scale, so an active limit with a multiplier above 1e-4 moment_scale is met to 1e-6
    rad (tol = 1e-10). Meaningful for converged tasks."""
    return active_in_limits(absolute_to_relative(jnp.asarray(q)), arm.joint_limits, tol)


def _joint_angles_out(arm: PlanarArm, q):
    """Final absolute angles: unlimited joints wrapped to [-pi, pi), limited ones as solved, so
    that `absolute_to_relative` of the result lies inside the limits."""
    theta = absolute_to_relative(q)
    free = ~jnp.isfinite(arm.joint_limits[:, 0]) & ~jnp.isfinite(arm.joint_limits[:, 1])
    return jnp.cumsum(jnp.where(free, wrap_angle(theta), theta), -1)


def _null_projector(m, rows):
    """Orthogonal projector onto the null space of the rows of m (k, n) selected by `rows`."""
    m = jnp.where(rows[:, None], m, 0.0)
    _, sv, vt = jnp.linalg.svd(m, full_matrices=True)
    n = m.shape[1]
    sv = jnp.concatenate([sv, jnp.zeros(max(0, n - sv.shape[0]), sv.dtype)])[:n]
    ranked = sv > 1e-10 * jnp.maximum(sv[0], jnp.finfo(sv.dtype).tiny)
    return jnp.eye(n, dtype=m.dtype) - (vt.T * ranked) @ vt


def _reduced_is_pd(w, projector, scale):
    """Z^T W Z > 0 (Z spanning range(projector)): P W P + scale (I - P) positive definite
    (with a margin of CURVATURE_FLOOR * scale), by a Cholesky factorisation that fails."""
    p = projector
    eye = jnp.eye(w.shape[0], dtype=w.dtype)
    test = p @ w @ p + scale * (eye - p) - CURVATURE_FLOOR * scale * eye
    return jnp.all(jnp.isfinite(jnp.linalg.cholesky(test)))


def _pieces(arm, target, q, lam, z, g_mat, b, mask):
    """Stationarity residual of the Lagrangian (eq 7 minus z^T c), diagonal Hessian of eq 7,
    h (eq 3), J = dFK/dq and the slacks c (1 where a bound is unset)."""
    l = arm.link_lengths
    c, s = jnp.cos(q), jnp.sin(q)
    grad, d = lagrangian_derivatives(arm, c, s, lam)
    jac = jnp.stack([-l * s, l * c])
    h = target - jnp.stack([jnp.sum(l * c), jnp.sum(l * s)])
    slack = jnp.where(mask, g_mat @ q - b, 1.0)
    return grad - g_mat.T @ z, d, h, jac, slack


def _errors(arm, r_stat, h, slack, z, mu, mask):
    """Scaled KKT error of the barrier problem at mu (mu = 0: of the real problem)."""
    ms = moment_scale(arm)
    base = jnp.maximum(jnp.max(jnp.abs(r_stat)) / ms,
                       jnp.max(jnp.abs(h)) / jnp.sum(arm.link_lengths))
    comp = jnp.max(jnp.where(mask, jnp.abs(z * slack - mu), 0.0), initial=0.0) / ms
    return jnp.maximum(base, comp)


class _Carry(NamedTuple):
    """Loop state of one task."""

    q: jax.Array         # (n,) absolute angles, strictly inside the limits
    lam: jax.Array       # (2,) multipliers of h
    z: jax.Array         # (2n,) multipliers of the bounds c >= 0 (0 where a bound is unset)
    mu_rel: jax.Array    # () barrier parameter / moment_scale
    res: jax.Array       # () scaled KKT error of the limited problem (`_errors` at mu = 0)
    it: jax.Array        # () iterations taken
    singular: jax.Array  # () the last step met a rank-deficient J
    active: jax.Array    # () finite input and reachable target


def _tridiagonal_ldl(diag, off, floor):
    """Pivots p and multipliers m of W = L diag(p) L^T for a symmetric tridiagonal W (n static,
    unrolled; no pivoting, pivots floored at +-floor as newton.py floors d). By Sylvester's law
    W has as many negative eigenvalues as p has negative entries."""
    p, m = [diag[0]], []
    for j in range(diag.shape[0] - 1):
        pj = jnp.where(jnp.abs(p[j]) < floor, jnp.where(p[j] < 0, -floor, floor), p[j])
        p[j] = pj
        m.append(off[j] / pj)
        p.append(diag[j + 1] - m[j] * off[j])
    p[-1] = jnp.where(jnp.abs(p[-1]) < floor, jnp.where(p[-1] < 0, -floor, floor), p[-1])
    return jnp.stack(p), m


def _tridiagonal_solve(p, m, rhs):
    """W^-1 rhs (rhs: (n, k)) from `_tridiagonal_ldl`."""
    n = rhs.shape[0]
    y = [rhs[0]]
    for j in range(n - 1):
        y.append(rhs[j + 1] - m[j] * y[j])
    x = [y[n - 1] / p[n - 1]]
    for j in range(n - 2, -1, -1):
        x.append(y[j] / p[j] - m[j] * x[-1])
    return jnp.stack(x[::-1])


def _schur(d, joint_sigma, rhs, jac, floor):
    """W = diag(d) + G^T diag(sigma) G is tridiagonal: diagonal d_i + s_i + s_{i+1}, off-diagonal
    -s_{i+1}, with s_i the sigma of joint i's two bounds. Returns (wrong inertia, W^-1 rhs,
    Schur complement S = J W^-1 J^T as (sxx, sxy, syy)); Haynsworth's theorem as in
    `problem.reduced_hessian_is_pd` tests the inertia from the pivots of W and S."""
    nxt = jnp.concatenate([joint_sigma[1:], jnp.zeros(1, d.dtype)])
    p, m = _tridiagonal_ldl(d + joint_sigma + nxt, -joint_sigma[1:], floor)
    w_inv_rhs = _tridiagonal_solve(p, m, rhs)
    s = (jac[0] @ w_inv_rhs[:, 1], jac[0] @ w_inv_rhs[:, 2], jac[1] @ w_inv_rhs[:, 2])
    return ~kkt_inertia_is_correct(p, *s), w_inv_rhs, s


def _step(arm, target, carry: _Carry, options: SolverOptions, g_mat, b, mask) -> _Carry:
    """One primal-dual step of the loop state `_Carry`.

    Safeguards as newton.py (inertia correction, step cap) plus the fraction-to-boundary rule;
    no merit line search, so with no finite limit these are newton.py's steps (applied
    additively rather than by its Cayley retraction).
    """
    q, lam, z, mu_rel = carry.q, carry.lam, carry.z, carry.mu_rel
    n, ms = arm.n, moment_scale(arm)
    r_stat, d, h, jac, slack = _pieces(arm, target, q, lam, z, g_mat, b, mask)
    # barrier update (Fiacco-McCormick): the subproblem at mu is solved to 10 mu
    mu_rel = next_barrier(mu_rel, _errors(arm, r_stat, h, slack, z, mu_rel * ms, mask),
                          options.tol)
    mu = mu_rel * ms
    floor = CURVATURE_FLOOR * ms
    d = jnp.where(jnp.abs(d) < floor, jnp.where(d < 0, -floor, floor), d)
    sigma = jnp.where(mask, z / slack, 0.0)
    g_mu = r_stat + g_mat.T @ z - g_mat.T @ jnp.where(mask, mu / slack, 0.0)  # barrier grad L
    rhs = jnp.stack([g_mu, jac[0], jac[1]], -1)  # W^-1 of these three columns
    joint_sigma = sigma[:n] + sigma[n:]
    # inertia correction: where Z^T W Z is not positive definite use
    # |H| + G^T diag(z/c) G, positive definite; with no finite limit it is newton.py's |D|
    wrong, w_inv_rhs, schur = _schur(d, joint_sigma, rhs, jac, floor)
    _, w_inv_abs, schur_abs = _schur(jnp.abs(d), joint_sigma, rhs, jac, floor)
    w_inv_rhs = jnp.where(wrong, w_inv_abs, w_inv_rhs)
    sxx, sxy, syy = (jnp.where(wrong, b_, a_) for a_, b_ in zip(schur, schur_abs))
    w_inv_g, w_inv_jx, w_inv_jy = w_inv_rhs[:, 0], w_inv_rhs[:, 1], w_inv_rhs[:, 2]
    rx, ry = -(h[0] + jac[0] @ w_inv_g), -(h[1] + jac[1] @ w_inv_g)
    det = sxx * syy - sxy ** 2
    singular = jnp.abs(det) <= 1e-15 * (jnp.abs(sxx) + jnp.abs(syy)) ** 2  # as newton.py
    inv_det = 1.0 / jnp.where(singular, 1.0, det)
    dlam = jnp.stack([(syy * rx - sxy * ry), (sxx * ry - sxy * rx)]) * inv_det
    step = jnp.concatenate([-(w_inv_g + w_inv_jx * dlam[0] + w_inv_jy * dlam[1]), dlam])
    singular = singular | ~jnp.all(jnp.isfinite(step))
    step = jnp.where(singular, 0.0, step)
    dq, dlam = step[:n], step[n:]
    gdq = g_mat @ dq
    dz = jnp.where(mask, mu / slack - z - sigma * gdq, 0.0)
    tau = boundary_tau(mu_rel)
    alpha = jnp.minimum(options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                       jnp.finfo(dq.dtype).tiny), 1.0)
    alpha = jnp.minimum(alpha, fraction_to_boundary(
        jnp.where(mask, slack, 1.0), jnp.where(mask, gdq, 0.0), tau))
    alpha_z = fraction_to_boundary(jnp.where(mask, z, 1.0), dz, tau)
    q = q + alpha * dq
    lam = lam + alpha * dlam
    slack = jnp.where(mask, g_mat @ q - b, 1.0)
    z = clip_multipliers(z + alpha_z * dz, mu, slack, mask)
    r_stat, _, h, _, slack = _pieces(arm, target, q, lam, z, g_mat, b, mask)
    return carry._replace(q=q, lam=lam, z=z, mu_rel=mu_rel,
                          res=_errors(arm, r_stat, h, slack, z, 0.0, mask), it=carry.it + 1,
                          singular=singular)




def _init(arm, target, q0, lam0, options: SolverOptions) -> _Carry:
    g_mat, b, mask = bounds(arm)
    q = project_into_limits(arm, jnp.where(jnp.isfinite(q0), q0, 0.0), options.margin)
    mu_rel = jnp.asarray(options.mu0, q.dtype)
    z = jnp.where(mask, mu_rel * moment_scale(arm) / jnp.where(mask, g_mat @ q - b, 1.0), 0.0)
    r_stat, _, h, _, slack = _pieces(arm, target, q, lam0, z, g_mat, b, mask)
    return _Carry(q, lam0, z, mu_rel, _errors(arm, r_stat, h, slack, z, 0.0, mask),
                  jnp.asarray(0), jnp.asarray(False),
                  all_finite(target, q0, lam0) & target_reachable(arm, target))


def _running(carry: _Carry, options: SolverOptions, cap):
    return carry.active & (carry.res > options.tol) & (carry.it < cap) & ~carry.singular \
        & jnp.isfinite(carry.res)


def _iterate(arm, target, carry: _Carry, options: SolverOptions, cap) -> _Carry:
    """Steps until converged, failed, or `cap` iterations in all."""
    g_mat, b, mask = bounds(arm)
    return jax.lax.while_loop(lambda cr: _running(cr, options, cap),
                              lambda cr: _step(arm, target, cr, options, g_mat, b, mask), carry)


def _finish(arm, target, q0, lam0, carry: _Carry, options: SolverOptions) -> Solution:
    g_mat, b, mask = bounds(arm)
    ms = moment_scale(arm)
    q, lam, z = carry.q, carry.lam, carry.z
    _, d, _, jac, slack = _pieces(arm, target, q, lam, z, g_mat, b, mask)
    active = mask & (z / ms > slack)
    # second-order test on the tangent space of h and the active limits
    projector = _null_projector(jnp.concatenate([jac, g_mat]),
                                jnp.concatenate([jnp.ones(2, bool), active]))
    status = classify(all_finite(target, q0, lam0), target_reachable(arm, target),
                      jnp.isfinite(carry.res) & jnp.all(jnp.isfinite(q)), carry.singular,
                      carry.res <= options.tol, _reduced_is_pd(jnp.diag(d), projector, ms))
    eta = jnp.sum(moment_coefficients(arm) * jnp.cos(q))  # eq 6
    return Solution(_joint_angles_out(arm, q), lam, eta, status, carry.it, carry.res)


def limited_kernel(arm: PlanarArm, options: SolverOptions) -> Kernel:
    """This loop for `core.batching` (arm and options bound); starts are first moved inside
    the limits (`project_into_limits`)."""
    return Kernel(lambda t, q0, lam0: _init(arm, t, q0, lam0, options),
                  lambda st, cap: _running(st, options, cap),
                  lambda t, st, cap: _iterate(arm, t, st, options, cap),
                  lambda t, q0, lam0, st: _finish(arm, t, q0, lam0, st, options),
                  options.barrier_max_iter)
