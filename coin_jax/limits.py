"""Joint limits lo_i <= theta_i <= hi_i on the relative angles (issue 8), by interior point.

The problem is eq 3 with inequalities: min eta(q) s.t. h(q) = 0 and c(q) = G q - b >= 0, where
c stacks theta - lo and hi - theta (theta = D q, D the difference matrix; DESIGN.md: limits
are on theta, q is absolute). Unset (infinite) bounds are masked out.

Method: a primal-dual interior point (the IPOPT scheme without its filter). The log barrier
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
exceeds its slack, z_j / moment_scale > c_j.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import coin as _coin
from . import training as _training
from .arm import PlanarArm
from .kinematics import absolute_to_relative, wrap_angle
from .moment import moment_coefficients
from .newton import Solution, Status, target_reachable
from .problem import (kkt_inertia_is_correct, lagrangian_derivatives, moment_scale,
                      multiplier_estimate)

_TWO_PI = 2 * np.pi
_MU_DECREASE, _MU_POWER, _MU_SOLVED = 0.2, 1.5, 10.0  # IPOPT's kappa_mu, theta_mu, kappa_eps
_Z_SPREAD = 1e10  # z_j c_j is kept within [mu / spread, mu * spread] (IPOPT's kappa_Sigma)
_CURVATURE_FLOOR = 1e-12  # smallest |d2L/dq2| and curvature margin, x moment_scale (newton.py)


@dataclasses.dataclass(frozen=True)
class LimitOptions:
    """Interior-point settings (static: hashable).

    tol: scaled KKT residual (stationarity, h, complementarity) at which a task converged.
    max_iter: iteration cap per task (the barrier path needs more steps than plain Newton).
    max_step: largest change of any link angle in one step, rad (as `SolverOptions`).
    mu0: initial barrier parameter, relative to `moment_scale`.
    margin: starts are moved at least min(margin, (hi - lo) / 4) rad inside their limits.
    """

    tol: float = 1e-10
    max_iter: int = 80
    max_step: float = 0.5
    mu0: float = 1e-2
    margin: float = 1e-2


# ----------------------------------------------------------------------------- helpers
def _difference_matrix(n: int, dtype):
    """theta = D q (theta_1 = q_1, theta_i = q_i - q_{i-1})."""
    return jnp.eye(n, dtype=dtype) - jnp.eye(n, k=-1, dtype=dtype)


def _bounds(arm: PlanarArm):
    """G (2n, n), b (2n,) and the finite mask (2n,) of c = G q - b >= 0."""
    n = arm.n
    lo, hi = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    d = _difference_matrix(n, lo.dtype)
    mask = jnp.concatenate([jnp.isfinite(lo), jnp.isfinite(hi)])
    b = jnp.where(mask, jnp.concatenate([lo, -hi]), 0.0)
    return jnp.concatenate([d, -d]), b, mask


def project_into_limits(arm: PlanarArm, q, margin: float = LimitOptions.margin):
    """Absolute angles (..., n) whose joint angles lie strictly inside the limits.

    Each theta_i is shifted by a multiple of 2 pi to the representative nearest to
    [lo_i, hi_i], then clipped at least min(margin, (hi_i - lo_i) / 4) inside; joints with no
    limit at all are wrapped to [-pi, pi). The result need not reach the target any more.
    """
    theta = absolute_to_relative(q)
    lo, hi = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    fin_lo, fin_hi = jnp.isfinite(lo), jnp.isfinite(hi)
    safe_lo, safe_hi = jnp.where(fin_lo, lo, 0.0), jnp.where(fin_hi, hi, 0.0)
    above = safe_lo + jnp.mod(theta - safe_lo, _TWO_PI)  # representative in [lo, lo + 2 pi)
    # above hi: take the nearer of hi (from above) and lo (from below, one turn down)
    above = jnp.where((above > hi) & (above - hi > safe_lo - (above - _TWO_PI)),
                      above - _TWO_PI, above)
    below = safe_hi - jnp.mod(safe_hi - theta, _TWO_PI)  # representative in (hi - 2 pi, hi]
    theta = jnp.where(fin_lo, above, jnp.where(fin_hi, below, wrap_angle(theta)))
    inset = jnp.minimum(margin, (hi - lo) / 4)
    theta = jnp.clip(theta, lo + inset, hi - inset)
    return jnp.cumsum(theta, -1)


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
    (with a margin of _CURVATURE_FLOOR * scale), by a Cholesky factorisation that fails."""
    p = projector
    eye = jnp.eye(w.shape[0], dtype=w.dtype)
    test = p @ w @ p + scale * (eye - p) - _CURVATURE_FLOOR * scale * eye
    return jnp.all(jnp.isfinite(jnp.linalg.cholesky(test)))


# ----------------------------------------------------------------------------- the loop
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


def _fraction_to_boundary(value, step, tau):
    """Largest alpha in (0, 1] with value + alpha step >= (1 - tau) value (value > 0)."""
    ratio = jnp.where(step < 0, -tau * value / jnp.where(step < 0, step, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


class _Carry(NamedTuple):
    """Loop state of one task."""

    q: jax.Array         # (n,) absolute angles, strictly inside the limits
    lam: jax.Array       # (2,) multipliers of h
    z: jax.Array         # (2n,) multipliers of the bounds c >= 0 (0 where a bound is unset)
    mu_rel: jax.Array    # () barrier parameter / moment_scale
    it: jax.Array        # () iterations taken
    singular: jax.Array  # () the last step met a rank-deficient J
    solvable: jax.Array  # () finite input and reachable target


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


def _step(arm, target, carry, options: LimitOptions, g_mat, b, mask):
    """One primal-dual step of the loop state `_Carry`.

    Safeguards as newton.py (inertia correction, step cap) plus the fraction-to-boundary rule;
    no merit line search, so with no finite limit these are newton.py's steps (applied
    additively rather than by its Cayley retraction).
    """
    q, lam, z, mu_rel = carry.q, carry.lam, carry.z, carry.mu_rel
    n, ms = arm.n, moment_scale(arm)
    r_stat, d, h, jac, slack = _pieces(arm, target, q, lam, z, g_mat, b, mask)
    # barrier update (Fiacco-McCormick): the subproblem at mu is solved to 10 mu
    solved = _errors(arm, r_stat, h, slack, z, mu_rel * ms, mask) <= _MU_SOLVED * mu_rel
    mu_rel = jnp.where(solved, jnp.maximum(options.tol / 10, jnp.minimum(
        _MU_DECREASE * mu_rel, mu_rel ** _MU_POWER)), mu_rel)
    mu = mu_rel * ms
    floor = _CURVATURE_FLOOR * ms
    d = jnp.where(jnp.abs(d) < floor, jnp.where(d < 0, -floor, floor), d)
    sigma = jnp.where(mask, z / slack, 0.0)
    g_mu = r_stat + g_mat.T @ z - g_mat.T @ jnp.where(mask, mu / slack, 0.0)  # barrier grad L
    rhs = jnp.stack([g_mu, jac[0], jac[1]], -1)  # W^-1 of these three columns
    joint_sigma = sigma[:n] + sigma[n:]
    # inertia correction (DESIGN.md fact 5): where Z^T W Z is not positive definite use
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
    tau = jnp.maximum(0.99, 1.0 - mu_rel)
    alpha = jnp.minimum(options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                       jnp.finfo(dq.dtype).tiny), 1.0)
    alpha = jnp.minimum(alpha, _fraction_to_boundary(
        jnp.where(mask, slack, 1.0), jnp.where(mask, gdq, 0.0), tau))
    alpha_z = _fraction_to_boundary(jnp.where(mask, z, 1.0), dz, tau)
    q = q + alpha * dq
    lam = lam + alpha * dlam
    slack = jnp.where(mask, g_mat @ q - b, 1.0)
    z = jnp.where(mask, jnp.clip(z + alpha_z * dz, mu / (_Z_SPREAD * slack),
                                 _Z_SPREAD * mu / slack), 0.0)
    return carry._replace(q=q, lam=lam, z=z, mu_rel=mu_rel, it=carry.it + 1, singular=singular)


def _init(arm, target, q0, lam0, options: LimitOptions) -> _Carry:
    g_mat, b, mask = _bounds(arm)
    finite_in = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) \
        & jnp.all(jnp.isfinite(lam0))
    q = project_into_limits(arm, jnp.where(jnp.isfinite(q0), q0, 0.0), options.margin)
    mu_rel = jnp.asarray(options.mu0, q.dtype)
    z = jnp.where(mask, mu_rel * moment_scale(arm) / jnp.where(mask, g_mat @ q - b, 1.0), 0.0)
    return _Carry(q, lam0, z, mu_rel, jnp.asarray(0), jnp.asarray(False),
                  finite_in & target_reachable(arm, target))


def _running(arm, target, carry: _Carry, options: LimitOptions, cap):
    g_mat, b, mask = _bounds(arm)
    r_stat, _, h, _, slack = _pieces(arm, target, carry.q, carry.lam, carry.z, g_mat, b, mask)
    err = _errors(arm, r_stat, h, slack, carry.z, 0.0, mask)
    return carry.solvable & (err > options.tol) & (carry.it < jnp.minimum(cap, options.max_iter)) \
        & ~carry.singular & jnp.isfinite(err)


def _iterate(arm, target, carry: _Carry, options: LimitOptions, cap) -> _Carry:
    """Steps until converged, failed, or `cap` (traced) iterations in all."""
    g_mat, b, mask = _bounds(arm)
    return jax.lax.while_loop(lambda cr: _running(arm, target, cr, options, cap),
                              lambda cr: _step(arm, target, cr, options, g_mat, b, mask), carry)


def _finish(arm, target, q0, lam0, carry: _Carry, options: LimitOptions):
    g_mat, b, mask = _bounds(arm)
    ms = moment_scale(arm)
    q, lam, z = carry.q, carry.lam, carry.z
    r_stat, d, h, jac, slack = _pieces(arm, target, q, lam, z, g_mat, b, mask)
    res = _errors(arm, r_stat, h, slack, z, 0.0, mask)
    active = mask & (z / ms > slack)
    # second-order test on the tangent space of h and the active limits
    projector = _null_projector(jnp.concatenate([jac, g_mat]),
                                jnp.concatenate([jnp.ones(2, bool), active]))
    strict_min = _reduced_is_pd(jnp.diag(d), projector, ms)
    converged = res <= options.tol
    finite_in = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) \
        & jnp.all(jnp.isfinite(lam0))
    status = jnp.select(
        [~finite_in, ~target_reachable(arm, target), ~jnp.isfinite(res) | ~jnp.all(jnp.isfinite(q)),
         carry.singular, converged & ~strict_min, converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)
    eta = jnp.sum(moment_coefficients(arm) * jnp.cos(q))  # eq 6
    sol = Solution(_joint_angles_out(arm, q), lam, eta, status, carry.it, res)
    return sol, active.reshape(2, arm.n).T


def newton_solve_limited(arm: PlanarArm, target, q0, lam0, options: LimitOptions = LimitOptions()):
    """Solve one task within the arm's joint limits from (q0, lam0); vmap it for batches
    (`solve_limited_batch` for large ones).

    q0 is first moved inside the limits (`project_into_limits`). Returns (Solution, active):
    `Solution` as newton.py's, with q absolute angles whose joint angles
    `absolute_to_relative(q)` lie within the limits, and `active` (n, 2) bool, [lower, upper]
    per joint (the layout of `arm.joint_limits`), meaningful for converged tasks.
    """
    carry = _iterate(arm, target, _init(arm, target, q0, lam0, options), options,
                     options.max_iter)
    return _finish(arm, target, q0, lam0, carry, options)


# ----------------------------------------------------------------------------- batches
_init_block = jax.jit(jax.vmap(_init, (None, 0, 0, 0, None)), static_argnums=4)
_finish_block = jax.jit(jax.vmap(_finish, (None, 0, 0, 0, 0, None)), static_argnums=5)


@jax.jit(static_argnames=("options",))
def _iterate_block(arm, targets, carry, options, cap):
    carry = jax.vmap(_iterate, (None, 0, 0, None, None))(arm, targets, carry, options, cap)
    return carry, jax.vmap(_running, (None, 0, 0, None, None))(arm, targets, carry, options,
                                                                options.max_iter)


def solve_limited_batch(arm: PlanarArm, targets, q0, lam0, options: LimitOptions = LimitOptions(),
                        block: int = 256, first_pass: int = 16):
    """`vmap(newton_solve_limited)` over tasks (B, 2), starts (B, n), (B, 2), with the same
    per-task results, in blocks of `block` lanes: one compilation serves every batch size.

    Under vmap a while_loop runs every lane until the slowest stops (DESIGN.md fact 7), so
    every block first runs at most `first_pass` iterations; the lanes still running are then
    gathered into fresh blocks and finished. Returns NumPy (Solution, active (B, n, 2)).
    """
    targets, q0, lam0 = (np.asarray(x, dtype=float) for x in (targets, q0, lam0))
    batch = targets.shape[0]
    if batch == 0 or q0.shape != (batch, arm.n) or lam0.shape != (batch, 2):
        raise ValueError(f"expected targets (B, 2), q0 (B, {arm.n}), lam0 (B, 2) with B >= 1, got "
                         f"{targets.shape}, {q0.shape}, {lam0.shape}")

    def padded(x, size):  # idle copies of the first row fill the last block
        return np.concatenate([x, np.repeat(x[:1], size - len(x), 0)]) if size > len(x) else x

    def blocks(size):
        return range(0, -(-size // block) * block, block)

    size = -(-batch // block) * block
    targets, q0, lam0 = (padded(x, size) for x in (targets, q0, lam0))
    carry, running = [], []
    for i in blocks(size):
        # NumPy carries in both passes: one signature (no weak types), one compilation
        start = jax.tree_util.tree_map(np.asarray, _init_block(
            arm, targets[i:i + block], q0[i:i + block], lam0[i:i + block], options))
        out = _iterate_block(arm, targets[i:i + block], start, options, first_pass)
        carry.append(out[0])
        running.append(out[1])
    carry = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *carry)
    rest = np.flatnonzero(np.concatenate(running)[:batch])
    for i in blocks(len(rest)):  # the second pass, on the compacted unfinished lanes
        idx = padded(rest[i:i + block], block)
        sub = jax.tree_util.tree_map(lambda x: x[idx], carry)
        sub, _ = _iterate_block(arm, targets[idx], sub, options, options.max_iter)
        for x, y in zip(carry, sub):
            x[idx] = y
    parts = [_finish_block(arm, targets[i:i + block], q0[i:i + block], lam0[i:i + block],
                           jax.tree_util.tree_map(lambda x: x[i:i + block], carry), options)
             for i in blocks(size)]
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:batch], *parts)


def _best_of(sol: Solution, active, n_tasks: int):
    """Per task, over its candidates (flat batch of n_tasks x C, task-major): the lowest-eta
    converged strict minimum; with none, the first candidate (its status says why)."""
    sol, active = jax.tree_util.tree_map(lambda x: x.reshape(n_tasks, -1, *x.shape[1:]),
                                         (sol, active))
    ok = sol.status == Status.CONVERGED
    pick = np.where(ok.any(1), np.argmin(np.where(ok, sol.eta, np.inf), 1), 0)
    rows = np.arange(n_tasks)
    return Solution(*(x[rows, pick] for x in sol)), active[rows, pick]


def _check_targets(targets):
    targets = np.asarray(targets, dtype=float)
    if targets.ndim != 2 or targets.shape[1] != 2:
        raise ValueError(f"targets: expected shape (T, 2), got {targets.shape}")
    return targets


def _solve_candidates(arm, targets, q0, options):
    """The limited solve from every candidate start q0 (T, C, n), projected inside the
    limits with least-squares multipliers; the best per target."""
    t, c, n = q0.shape
    q0 = project_into_limits(arm, jnp.asarray(q0), options.margin)
    sol, active = solve_limited_batch(arm, np.repeat(targets, c, 0), q0.reshape(t * c, n),
                                      multiplier_estimate(arm, q0).reshape(t * c, 2), options)
    return _best_of(sol, active, t)


# ----------------------------------------------------------------------------- global search
def seeds_in_limits(arm: PlanarArm, target, key, n_seeds: int):
    """n_seeds postures (n_seeds, n) inside the joint limits, aimed at `target`.

    The first n-2 joint angles are uniform over their limits (a 2 pi window where a side is
    unset); the last two links close the chain by two-link inverse kinematics on a random
    elbow branch (as `multistart.feasible_seeds`), and the result is projected into the
    limits, so a seed reaches the target only where the last two joints' limits allow.
    """
    n, l = arm.n, arm.link_lengths
    lo, hi = arm.joint_limits[:n - 2, 0], arm.joint_limits[:n - 2, 1]
    start = jnp.where(jnp.isfinite(lo), lo, jnp.where(jnp.isfinite(hi), hi - _TWO_PI, -jnp.pi))
    width = jnp.minimum(hi - start, _TWO_PI)
    k_angles, k_elbow = jax.random.split(key)
    head = jnp.cumsum(start + width * jax.random.uniform(k_angles, (n_seeds, n - 2)), -1)
    elbow = jnp.where(jax.random.bernoulli(k_elbow, 0.5, (n_seeds,)), 1.0, -1.0)
    wrist = jnp.stack([jnp.cos(head) @ l[:-2], jnp.sin(head) @ l[:-2]], -1)
    to_target = target - wrist
    dist = jnp.maximum(jnp.linalg.norm(to_target, axis=-1), 1e-12)
    cos_alpha = jnp.clip((l[-2] ** 2 + dist ** 2 - l[-1] ** 2) / (2 * l[-2] * dist), -1.0, 1.0)
    q_second = jnp.arctan2(to_target[:, 1], to_target[:, 0]) + elbow * jnp.arccos(cos_alpha)
    last = to_target - l[-2] * jnp.stack([jnp.cos(q_second), jnp.sin(q_second)], -1)
    q = jnp.concatenate([head, q_second[:, None], jnp.arctan2(last[:, 1], last[:, 0])[:, None]], -1)
    return project_into_limits(arm, q)


_all_seeds = jax.jit(jax.vmap(seeds_in_limits, (None, 0, None, None)), static_argnums=3)


def multistart_solve_limited(arm: PlanarArm, targets, n_seeds: int = 256, seed: int = 0,
                             options: LimitOptions = LimitOptions(), progress: bool = False):
    """Global reference within the joint limits (paper II.E) for targets (T, 2): the
    lowest-eta converged strict local minimum over `n_seeds` seeds per task
    (`seeds_in_limits`; every task uses the same seed stream, so a task's answer does not
    depend on its batch). Returns NumPy (Solution, active (T, n, 2))."""
    targets = _check_targets(targets)
    if n_seeds < 1:
        raise ValueError(f"n_seeds: need at least 1, got {n_seeds}")
    key = jax.random.PRNGKey(seed)
    tasks_per_call = max(1, 4096 // n_seeds)  # bounds the memory of one call's seeds
    chunks = range(0, len(targets), tasks_per_call)
    if progress:
        from tqdm import tqdm
        chunks = tqdm(chunks, desc="multistart (limits)", unit="chunk", leave=False)
    results = []
    for i in chunks:
        part = targets[i:i + tasks_per_call]
        q0 = np.asarray(_all_seeds(arm, jnp.asarray(part), key, n_seeds))
        results.append(_solve_candidates(arm, part, q0, options))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *results)


# ----------------------------------------------------------------------------- COIN online
def coin_solve_limited(table: _training.TrainingTable, targets,
                       n_candidates: int = _coin.DEFAULT_CANDIDATES,
                       options: LimitOptions = LimitOptions()):
    """COIN within the joint limits of `table.arm` for targets (T, 2): the default method's
    rotated training postures (`coin.candidate_starts`), projected into the limits, then the
    interior-point solve from each; the lowest-eta converged candidate wins.
    Returns NumPy (Solution, active (T, n, 2))."""
    targets = _check_targets(targets)
    q0, _ = _coin.candidate_starts(table, targets, n_candidates)
    return _solve_candidates(table.arm, targets, np.asarray(q0), options)


# ----------------------------------------------------------------------------- training
def train_limited(arm: PlanarArm, n_samples: int = 200, n_seeds: int = 256, degree: int = 10,
                  seed: int = 0, progress: bool = False,
                  n_rays: int = 7) -> _training.TrainingTable:
    """`training.train` with the limited global search (`multistart_solve_limited`).

    The mirror branch on the horizontal rays is only chosen by continuation when the limits
    are mirror-symmetric (`PlanarArm.mirror_symmetric`); samples with no feasible minimum
    (targets the limits forbid) stay NaN. For asymmetric limits the online mirror candidates
    of `coin.warm_starts` are still tried, projected into the limits, but they are not
    optima of the mirrored ray.
    """
    def search(arm, targets, **kwargs):
        return multistart_solve_limited(arm, targets, **kwargs)[0]

    return _training.train(arm, n_samples, n_seeds, degree, seed, progress, n_rays,
                           global_search=search)
