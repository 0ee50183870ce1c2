"""Newton on the spatial KKT system (eq 7) within the joint limits, and the multistart
reference (II.E).

In relative angles the Hessian is not diagonal, so the planar O(n) Schur trick (docs/design.md,
fact 6) does not apply; the step is solved in the null space of J instead (`_step`):
J^T = Q [R; 0] by three Householder reflections (Q = [Y Z]), M = Q^T W Q, and
    R^T p_y = h,   (Z^T W Z + s I) p_z = -Z^T (g + W Y p_y),   dq = Y p_y + Z p_z,
    R dlam = -Y^T (g + (W + s I) dq),
which is the dense [[W + s I, J^T], [J, 0]] [dq; dlam] = [-g; h] of eq 7, step for step (the
same iterates, iteration counts and statuses as the dense LU solve; tests). A Cholesky of
the reduced Hessian Z^T W Z is the inertia test; only where it fails is its smallest
eigenvalue computed (`_min_eig`), for today's shift s = INERTIA_SHIFT moment_scale
- 2 lam_min. The loop carries grad L, its Hessian, h, J, the slacks and the floor rows,
evaluated once per iteration.
No SVD, eigendecomposition or LU on the path; J lost rank where R's diagonal collapses.

Joint limits: eq 3 with lo_i <= q_i <= hi_i wherever `chain.joint_limits` is finite.
Spatial q are the joint angles themselves, so the slacks are c = [q - lo; hi - q] >= 0
(G = [I; -I], where planar/limits.py's G = [D; -D] acts on absolute angles). The method is
the primal-dual interior point of core/interior.py, in the same while_loop as the unlimited solve: the
log barrier -mu sum log c_j is added to L of eq 7, and Newton on the perturbed KKT conditions
    grad L - G^T z = 0,   h = 0,   z_j c_j = mu
eliminates the bound multipliers z. What is left is the system of eq 7 with a diagonal
added to the Hessian:
    [[H + diag(z/c), J^T], [J, 0]] [dq; dlam] = [-(grad L - G^T mu/c); h],
with the same inertia correction (docs/design.md, fact 5) and step cap. As in planar/limits.py, mu falls
superlinearly each time the barrier subproblem is solved to 10 mu, the fraction-to-boundary
rule (tau = max(0.99, 1 - mu)) keeps c > 0 and z > 0, and z c stays within a factor 1e10 of mu.
A warm start outside the limits (a rotated training posture may be) is first moved strictly
inside, at least min(margin, (hi - lo) / 4) rad (`limits.project_into_limits`); joints without
limits keep their start. Unset bounds are masked: their slack is 1 and their z, barrier terms
and step bound are exactly 0 (or 1), so on a chain without a finite limit every iterate is the
unlimited Newton iterate, bit for bit.

The floor (`floor=`, a height y in the base frame; None: none). Every joint origin stays
above the plane: c_f = y_j(q) - floor >= 0 are rows of the same slack vector after the
bounds, G = [I; -I; A_f] with A_f = dy/dq, so the same barrier, multipliers, fraction-to-
boundary rule and barrier update serve them; their curvature -sum z_j d^2 y_j joins the
Hessian (rows and curvature in closed form, `problem.height_derivatives`), and since y is
nonlinear in q the step is also halved until every row stays positive
(`core.interior.halve_until`). A start with a joint on or below the plane cannot enter the
barrier: the task ends at 0 iterations as max_iter. A target below the plane is unreachable
(status); with the tip on the target above it, every straight segment between consecutive
joint origins and the tip is above the plane too (the plane's upper side is convex). The second-order test runs on the null
space of J, the fixed joints' rows and the active floor rows (`tangent_min_eig`). Without a
floor (the static default) the loop traces to the same program as before, bit for bit.

Flat joints (docs/urdf.md). A wrist that rolls about an axis through the
tip and through its link's COM moves neither the tip nor eta: L does not depend on that joint
at all, the reduced Hessian has an exact zero eigenvalue at every KKT point, and every
posture of the joint is equally optimal. Such a joint is detected at the start: its Jacobian
column is 0 to FLAT_TOL reach, and its Hessian column and gradient entry to FLAT_TOL
moment_scale (`flat_joints`; FLAT_TOL is raised to FLAT_EPS float eps in float32). It is
held at its start (moved inside its limits first), its limits are left out of the barrier
(which would otherwise pull it to the middle of its range), and its direction is left out of
the second-order test, like an active limit. So the solver returns the optimum nearest the
warm start along flat joints, the other joints see exactly the Newton iterates of the chain
without the flat joint, and the answer is CONVERGED where the rest of the reduced Hessian is
positive definite: a minimum that is strict except along the flat joints. Flatness is not a
separate status: `flat_joints(chain, q)` says which joints of a solution are free. A joint that
is nearly but not exactly flat (a COM 1e-4 moment_scale off the roll axis, as the xArm's and
the Panda's last links) is not flat: its small curvature decides as for any joint. Flat
directions that are not single joints (two coincident roll axes turning against each other)
are not detected and still end as NOT_MINIMUM.

Status as `core.solution.Status`. CONVERGED: stationarity, h and complementarity
(max z_j c_j / moment_scale) below tol, and the reduced Hessian of the barrier-free problem on
the null space of J, of the active limits' rows and of the flat joints' rows positive definite
(planar/limits.py's second-order test, by a Cholesky of that reduced Hessian less STRICT_MIN
moment_scale). A start from which the limits block the target ends as max_iter, or as
singular where the iterate, pressing into the limits geometrically, would next leave
floating-point range (a slack rounded to 0, multipliers overflowing): that step is refused and
the last iterate returned, so finite inputs never give a non-finite posture (`_step`).
`active_limits` reports which limits a solution meets. Joints without limits are returned
wrapped to [-pi, pi); limited joints as solved, within their limits (hi may exceed pi: the
Panda's joint 6).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from ..core.batching import Kernel, chunked, first_true, map_blocks, rarely, solve_batch
from ..core.interior import (ACTIVE_TOL, active_in_limits, boundary_tau, clip_multipliers,
                             fraction_to_boundary, free_joints, halve_until, into_box,
                             next_barrier, uniform_in_limits)
from ..core.selection import best_candidate
from ..core.solution import (MULTISTART_OPTIONS, Solution, SolverOptions, all_finite, classify)
from .chain import SpatialChain
from .problem import (TippingAxis, height_derivatives, height_rows, joint_heights,
                      lagrangian_derivatives, lateral_axis, moment_scale, multiplier_estimate,
                      solve_symmetric3, target_reachable, tilting_moment)

INERTIA_SHIFT = 1e-2  # smallest Hessian shift of the inertia correction, times moment_scale
STRICT_MIN = 1e-9     # smallest reduced-Hessian eigenvalue of a strict minimum, x moment_scale
FLAT_TOL = 1e-9       # a joint is flat where |J col| <= FLAT_TOL reach and |H col|, |dL/dq_i|
                      # <= FLAT_TOL moment_scale (at least FLAT_EPS float eps: float32)
FLAT_EPS = 64.0
SINGULAR_TOL = 1e-10  # J lost rank: min |R_kk| <= SINGULAR_TOL max |R_kk| (R of the QR of J^T)
NULL_TOL = 1e-10     # singular values below NULL_TOL x the largest span a null space
SOLVE_TOL = 1e-8      # relative KKT residual of a step above which the solve counts as failed
SOLVE_EPS = 100.0     # ... and at least SOLVE_EPS float eps (float32: 1.2e-5)
MARGIN = SolverOptions.margin  # default: starts move at least min(MARGIN, (hi - lo) / 4) inside
# spatial11, 16,000 COIN lanes (median 8, max 30 iterations): 6/64/3 took 0.42x the time of one
# vmap over all lanes, 10/256/to the cap 0.73x (bench/spatial_newton.py, docs/benchmarks.md)
FIRST_PASS = 6   # iterations every lane gets before the unfinished ones are compacted
BLOCK = 64       # lanes per vmapped block of `newton_solve_batch` (`lane_block`) ...
WIDE_BLOCK = 512  # ... and for large batches on more than one core
TAIL_STEP = 3    # ... and iterations per compacted round of the unfinished lanes
# lanes gathered per round of the inertia correction (`_inertia_lanes`), at least an eighth
# of a block: gathering 16 of 64 took 6-8 % off spatial11's coin_solve (Xeon VM); rounds, one
# copy of the correction compiled, took about 3 s off each solver program's compile (AMD VM)
SHIFT_GATHER = 16
_LAGUERRE_ITERATIONS = 64     # cap of the smallest-eigenvalue iteration: 3-7 on random reduced
                              # Hessians, about 15 where a barrier term makes the spread 1e6


class _State(NamedTuple):
    """Loop carry of one task: the iterate, its derivatives (evaluated once per iteration, at
    the end of the step that produced it, as coin_jax/newton.py's `_State`), flags."""

    q: jax.Array         # (n,) joint angles, strictly inside the limits
    lam: jax.Array       # (3,) multipliers of h
    z: jax.Array         # (2n,) multipliers of c >= 0 ([lower; upper]; 0 where unset or flat),
                         # (3n,) with the floor rows after them
    mu_rel: jax.Array    # () barrier parameter / moment_scale
    grad: jax.Array      # (n,) grad_q L at (q, lam), without the barrier
    hess: jax.Array      # (n, n) its Hessian
    h: jax.Array         # (3,) P_d - FK(q)
    jac: jax.Array       # (3, n) dFK/dq
    slack: jax.Array     # (2n,) or (3n,) c at q (`_slack`, the task's mask)
    rows: jax.Array | None  # (n, n) the floor rows A_f at q (`_floor_rows`); None without
    res: jax.Array       # () scaled KKT error of the limited problem (`_errors` at mu = 0)
    it: jax.Array        # () iterations taken
    singular: jax.Array  # () the last step met a singular KKT matrix
    active: jax.Array    # () solvable task (finite input, reachable target)
    flat: jax.Array      # (n,) exactly flat joints of the start (frozen; module docstring)


# ----------------------------------------------------------------------------- limits
def _bounds(chain, floor=None):
    """b (2n,), the mask (2n,) of the slacks c = [q; -q] - b = [q - lo; hi - q] (finite
    bounds) and the floor height; with a floor the mask has n more entries, the joint
    origins' heights above it (`_slack`)."""
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    mask = jnp.concatenate([jnp.isfinite(lo), jnp.isfinite(hi)])
    b = jnp.where(mask, jnp.concatenate([lo, -hi]), 0.0)
    if floor is not None:
        mask = jnp.concatenate([mask, jnp.ones(chain.n, bool)])
    return b, mask, floor


def _slack(chain, q, bounds, mask):
    """c (2n,), with the floor [c; y_j(q) - floor] (3n,); 1 where a bound is unset, so that
    masked terms stay finite."""
    b, _, floor = bounds
    c = jnp.concatenate([q, -q]) - b
    if floor is not None:
        c = jnp.concatenate([c, joint_heights(chain, q) - floor])
    return jnp.where(mask, c, 1.0)


def _bound_force(v, rows=None):
    """G^T v for G = [I; -I] (lower minus upper entries), with the floor G = [I; -I; A_f],
    A_f = `rows` (n, n) the heights' Jacobian; (n,)."""
    n = v.shape[0] // 2 if rows is None else v.shape[0] // 3
    force = v[:n] - v[n:2 * n]
    return force if rows is None else force + rows.T @ v[2 * n:]


def _bound_step(dq, rows=None):
    """G dq, (2n,) or (3n,)."""
    step = jnp.concatenate([dq, -dq])
    return step if rows is None else jnp.concatenate([step, rows @ dq])


# ----------------------------------------------------------------------------- the floor
def floor_array(floor, dtype=None):
    """None, or the floor height as a device scalar of `dtype` (default: JAX's float type),
    as the solvers take it (a static None traces the floor-free program)."""
    return None if floor is None else jnp.asarray(floor, dtype or jnp.result_type(float))


def _reachable(chain, target, floor):
    """`target_reachable`, and with a floor the target on or above it: the tip is the last
    point of the chain, so joint origins and tip above the plane keep every straight segment
    between them above it too."""
    ok = target_reachable(chain, target)
    return ok if floor is None else ok & (target[1] >= floor)


def _floor_rows(chain, q, floor):
    """A_f = dy/dq (n, n), or None without a floor (`problem.height_rows`)."""
    return None if floor is None else height_rows(chain, q)[1]


def _floor_curvature(chain, q, z_f):
    """sum_j z_j d^2 y_j / dq^2 (n, n): the floor rows' term of the barrier Lagrangian's
    Hessian (L - z^T c)."""
    return height_derivatives(chain, q, z_f)[2]


def into_limits(chain, q, margin: float = MARGIN):
    """q (n,) with every limited joint strictly inside its limits, at least min(margin,
    (hi - lo) / 4) rad (`core.interior.into_box`), and the others unchanged."""
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    return jnp.where(free_joints(chain.joint_limits), q, into_box(q, lo, hi, margin))


def _inner_box(chain):
    """The bounds moved min(MARGIN, (hi - lo) / 4) inside (+-inf where unset), (n,) each."""
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    inset = jnp.minimum(MARGIN, (hi - lo) / 4)
    return lo + inset, hi - inset


def active_limits(chain: SpatialChain, q, tol: float = ACTIVE_TOL):
    """Which limits a solution q (..., n) meets: (..., n, 2) bool, [lower, upper] as
    `chain.joint_limits`, where a finite bound lies within tol rad of q.

    A converged interior point has z_j c_j <= tol * moment_scale, so an active limit whose
    multiplier z_j exceeds 1e-4 moment_scale is met within 1e-6 rad (tol = 1e-10).
    Meaningful for converged tasks; pass q as the solvers return it (limited joints are not
    wrapped)."""
    return active_in_limits(q, chain.joint_limits, tol)


# ----------------------------------------------------------------------------- flat joints
def _flat_tol(dtype):
    return max(FLAT_TOL, FLAT_EPS * float(jnp.finfo(dtype).eps))


def _flat(chain, grad, hess, jac):
    """(n,) bool: joints that move neither the tip nor L to second order (module docstring)."""
    scale, reach = moment_scale(chain)
    tol = _flat_tol(grad.dtype)
    return (jnp.max(jnp.abs(jac), 0) <= tol * reach) & (jnp.max(jnp.abs(hess), 0) <= tol * scale) \
        & (jnp.abs(grad) <= tol * scale)


def flat_joints(chain: SpatialChain, q, lam=None, axis: TippingAxis | None = None):
    """Which joints of posture q (n,) are flat: neither the tip nor eta - lam^T h depends on
    them to second order (a wrist roll about an axis through the tip and its link's COM),
    (n,) bool. The solvers keep such joints at their start (module docstring)."""
    lam = jnp.zeros(3, jnp.result_type(q)) if lam is None else lam
    grad, hess, _, jac = lagrangian_derivatives(chain, q, lam, jnp.zeros(3), axis)
    return _flat(chain, grad, hess, jac)


def _freeze(flat, scale, w, g, jac):
    """The KKT pieces with the flat joints held: their rows and columns of W replaced by those
    of scale I, their gradient entries and Jacobian columns by 0, so that their step is 0."""
    w = jnp.where(flat[:, None] | flat[None, :], jnp.diag(jnp.where(flat, scale, 0.0)), w)
    return w, jnp.where(flat, 0.0, g), jnp.where(flat[None, :], 0.0, jac)


# ----------------------------------------------------------------------------- linear algebra
# Small dense kernels written out in jnp (n and m = n - 3 are static): under vmap they become
# batched elementwise work, which XLA fuses, where LAPACK custom calls (svd, eigh, LU) run one
# tiny matrix at a time.
def _reflector(x, p):
    """(v, beta) of the Householder reflection H = I - beta v v^T that maps x (n,), whose
    entries above p are 0, onto a multiple of e_p; beta = 0 for x = 0."""
    norm = jnp.sqrt(jnp.sum(x * x))
    xp = x[p]
    v = x.at[p].add(jnp.where(xp >= 0, norm, -norm))
    vv = 2.0 * norm * (norm + jnp.abs(xp))  # = v . v
    return v, jnp.where(vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0)


def _householder(a):
    """QR of a (n, k), k <= n, by k reflections: [(v, beta)] with H_j = I - beta v v^T and
    H_{k-1} ... H_0 a = [R; 0]; returns the reflectors and that reduced a."""
    rows = jnp.arange(a.shape[0])
    refl = []
    for j in range(a.shape[1]):
        v, beta = _reflector(jnp.where(rows >= j, a[:, j], 0.0), j)
        a = a - (beta * v)[:, None] * (v @ a)[None, :]
        refl.append((v, beta))
    return refl, a


def _apply_qt(refl, y):
    """Q^T y for Q = H_0 H_1 ... (y (n,))."""
    for v, beta in refl:
        y = y - (beta * jnp.dot(v, y)) * v
    return y


def _apply_q(refl, y):
    """Q y (y (n,))."""
    for v, beta in reversed(refl):
        y = y - (beta * jnp.dot(v, y)) * v
    return y


def _congruence(refl, w):
    """Q^T W Q for symmetric W: per reflector W <- H W H = W - v u^T - u v^T with
    p = beta W v, u = p - beta/2 (v . p) v."""
    for v, beta in refl:
        p = beta * (w @ v)
        u = p - (0.5 * beta * jnp.dot(v, p)) * v
        w = w - jnp.outer(v, u) - jnp.outer(u, v)
    return w


def _cholesky(a):
    """Lower Cholesky factor of a (m, m) and whether a is positive definite (the inertia test;
    LAPACK fails on a pivot <= 0, where jnp returns NaNs). L is the identity where not, so
    that it stays finite. One LAPACK call (unrolled jnp code measured slower for few lanes
    and compiles slower)."""
    l = jnp.linalg.cholesky(a)
    ok = jnp.all(jnp.isfinite(l))
    return jnp.where(ok, l, jnp.eye(a.shape[0], dtype=a.dtype)), ok


def _cholesky_solve(l, b):
    """x with L L^T x = b."""
    return jax.scipy.linalg.cho_solve((l, True), b)


def _lower_solve(r_t, b):
    """x with R^T x = b, R (3, 3) upper (forward substitution)."""
    x0 = b[0] / r_t[0, 0]
    x1 = (b[1] - r_t[0, 1] * x0) / r_t[1, 1]
    x2 = (b[2] - r_t[0, 2] * x0 - r_t[1, 2] * x1) / r_t[2, 2]
    return jnp.stack([x0, x1, x2])


def _upper_solve(r, b):
    """x with R x = b, R (3, 3) upper (back substitution)."""
    x2 = b[2] / r[2, 2]
    x1 = (b[1] - r[1, 2] * x2) / r[1, 1]
    x0 = (b[0] - r[0, 1] * x1 - r[0, 2] * x2) / r[0, 0]
    return jnp.stack([x0, x1, x2])


def _min_eig(a):
    """Smallest eigenvalue of the symmetric a (m, m): Householder tridiagonalisation, then
    Laguerre's iteration on det(T - s I) from Gershgorin's lower bound. For a polynomial with
    real roots Laguerre's method from the left of the smallest root increases monotonically
    to it (cubically near it). The iteration runs on T / size (size: Gershgorin's bound on
    |T|'s eigenvalues), whose characteristic polynomials stay below 4^k (no overflow for
    m < 60 in float32). The same number as eigvalsh's first to a few units of round-off,
    without LAPACK."""
    m = a.shape[0]
    if m == 1:
        return a[0, 0]
    rows = jnp.arange(m)
    t = a
    for j in range(m - 2):  # T = H_{m-3} ... H_0 A H_0 ... H_{m-3}, tridiagonal
        t = _congruence([_reflector(jnp.where(rows > j, t[:, j], 0.0), j + 1)], t)
    alpha, off = jnp.diagonal(t), jnp.abs(jnp.diagonal(t, 1))
    size = jnp.max(jnp.abs(alpha)) + 2 * jnp.max(off)
    size = jnp.where(size > 0, size, 1.0)  # a zero matrix: Laguerre's first step gives 0
    alpha, off = alpha / size, off / size
    off2 = off * off
    radius = jnp.concatenate([off, jnp.zeros(1, t.dtype)]) + jnp.concatenate(
        [jnp.zeros(1, t.dtype), off])
    eps = jnp.finfo(t.dtype).eps
    s0 = jnp.min(alpha - radius) - 1e-3

    def moments(s):
        """G = sum 1/(s - l_i), H = sum 1/(s - l_i)^2 and whether s is below every l_i, from
        the characteristic polynomials p_k of T's leading blocks and their derivatives,
        p_k = (alpha_k - s) p_{k-1} - off_{k-1}^2 p_{k-2}: no division inside, so that XLA
        fuses the recurrence (the LDL^T pivots' form, a division per row, ran 1.9x slower
        over 1,024 lanes, docs/benchmarks.md). s is below every eigenvalue where every
        p_k > 0 (Sturm)."""
        one, zero = jnp.ones_like(s), jnp.zeros_like(s)
        p, dp, ddp = (one, alpha[0] - s), (zero, -one), (zero, zero)
        ok = p[1] > 0
        for k in range(1, m):
            w, b = alpha[k] - s, off2[k - 1]
            p, dp, ddp = ((p[1], w * p[1] - b * p[0]), (dp[1], w * dp[1] - p[1] - b * dp[0]),
                          (ddp[1], w * ddp[1] - 2.0 * dp[1] - b * ddp[0]))
            ok = ok & (p[1] > 0)
        g = dp[1] / p[1]  # (log p_m)'
        return g, g * g - ddp[1] / p[1], ok

    def body(c):
        s, g, h, _, it = c
        root = jnp.sqrt(jnp.maximum((m - 1) * (m * h - g * g), 0.0))
        step = m / (g - root)  # g < 0 below every eigenvalue: step < 0, s rises
        s_new = s - step
        # Laguerre does not pass the smallest root in exact arithmetic: where s_new is not
        # below every eigenvalue it hit one (exact for m <= 2 or a multiple root) or passed
        # it by round-off; either way it is the answer. So is an s_new so close below one
        # that the moments overflow (p_m of 1e-160: the next step would be inf - inf)
        g, h, below = moments(s_new)
        moving = below & jnp.isfinite(m * h - g * g) & (-step > 4 * eps * (jnp.abs(s_new) + 1))
        return s_new, g, h, moving, it + 1

    g, h, _ = moments(s0)
    return size * jax.lax.while_loop(lambda c: c[3] & (c[4] < _LAGUERRE_ITERATIONS), body,
                                     (s0, g, h, jnp.asarray(True), jnp.asarray(0)))[0]


def _shifted(m_zz, base):
    """The inertia correction of a reduced matrix m_zz (m, m) whose Cholesky failed:
    s = base - 2 lam_min (lam_min <= 0 its smallest eigenvalue) and the factor of m_zz + s I."""
    shift = (base - 2.0 * jnp.minimum(_min_eig(m_zz), 0.0)).astype(m_zz.dtype)
    return shift, _cholesky(m_zz + shift * jnp.eye(m_zz.shape[0], dtype=m_zz.dtype))[0]


def _inertia_one(m_zz, l0, pd, base):
    """(s, L): (0, l0) where m_zz is positive definite (pd; l0 its Cholesky factor), else
    `_shifted` (`_step`)."""
    return rarely(~pd, _shifted, (jnp.zeros((), m_zz.dtype), l0), m_zz, base)


_inertia = jax.custom_batching.custom_vmap(_inertia_one)


@_inertia.def_vmap
def _inertia_lanes(axis_size, in_batched, m_zz, l0, pd, base):
    """`_inertia` over lanes (its vmap rule): the correction only for the lanes that need
    it, max(SHIFT_GATHER, an eighth of the lanes) at a time (gathered, corrected, scattered
    back, until none is left).
    The plain vmap of `rarely` computes it for every lane of a block where any lane needs
    it: 24 % of spatial11's COIN lane-iterations need it, about half the lanes in each of
    the first three iterations, a few per block after the fifth. Each lane's result is the
    same function of its inputs (equal to round-off). One copy of the correction is
    compiled: a batch of at most that many lanes takes the plain vmap."""
    m_zz, l0, pd, base = (x if batched else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))
                          for x, batched in zip((m_zz, l0, pd, base), in_batched))
    gather = max(SHIFT_GATHER, axis_size // 8)
    if axis_size <= gather:
        return jax.vmap(_inertia_one)(m_zz, l0, pd, base), (True, True)

    def gather_round(carry):
        need, shift, factor = carry
        idx = first_true(need, gather, axis_size)
        s, l = jax.vmap(_shifted)(m_zz.at[idx].get(mode="clip"), base.at[idx].get(mode="clip"))
        return (need.at[idx].set(False, mode="drop"), shift.at[idx].set(s, mode="drop"),
                factor.at[idx].set(l, mode="drop"))

    _, shift, factor = jax.lax.while_loop(lambda c: jnp.any(c[0]), gather_round,
                                          (~pd, jnp.zeros(axis_size, m_zz.dtype), l0))
    return (shift, factor), (True, True)


def _reduce(jac, w):
    """QR of J^T (n, 3) by three Householder reflections, J^T = Q [R; 0], Q = [Y Z]:
    the reflectors, R (3, 3) and Q^T W Q (n, n), whose trailing (n-3, n-3) block is the
    reduced matrix Z^T W Z."""
    refl, a = _householder(jac.T)
    return refl, jnp.triu(a[:3]), _congruence(refl, w)


# ----------------------------------------------------------------------------- the loop
def _errors(chain, grad, h, z, slack, mask, mu, rows=None):
    """Scaled KKT error of the barrier problem at mu; at mu = 0 of the limited problem, which
    without a finite limit is the residual of eq 7 (max |grad L| / moment_scale, |h| / reach)."""
    scale, reach = moment_scale(chain)
    base = jnp.maximum(jnp.max(jnp.abs(grad - _bound_force(z, rows))) / scale,
                       jnp.max(jnp.abs(h)) / reach)
    return jnp.maximum(base, jnp.max(jnp.where(mask, jnp.abs(z * slack - mu), 0.0)) / scale)


def _task_mask(mask, flat):
    """The bounds the barrier sees: the finite ones, less those of flat (frozen) joints (and
    every floor row)."""
    floor_rows = mask.shape[0] - 2 * flat.shape[0]
    return mask & ~jnp.concatenate([flat, flat] + ([jnp.zeros(floor_rows, bool)]
                                                   if floor_rows else []))


def _step(chain, target, axis, options, bounds, st: _State) -> _State:
    """Primal-dual step on [[W + s I, J^T], [J, 0]] [dq; dlam] = [-grad L_mu; h] (eq 7),
    W = H + diag(z/c), grad L_mu = grad L - G^T mu/c, solved in the null space of J:
        J^T = Q [R; 0] (three reflections),  M = Q^T W Q,  dq = Q [p_y; p_z],
        R^T p_y = h,  (M_zz + s I) p_z = -(Q^T g)_z - M_zy p_y,
        R dlam = -(Q^T g)_y - (M_yy + s I) p_y - M_yz p_z,
    M_zz = Z^T W Z the reduced Hessian. Inertia correction (docs/design.md, fact 5): where its
    Cholesky fails (an eigenvalue <= 0) s = INERTIA_SHIFT moment_scale - 2 lam_min (shifting
    Z^T W Z by s, Z orthonormal), so that the tangential step descends; at a strict minimum
    s = 0 and the step is plain Newton (quadratic convergence). Without it Newton from random
    11-joint postures ends on saddles almost every time. Flat joints are held (`_freeze`)."""
    n = chain.n
    _, mask, floor = bounds
    mask = _task_mask(mask, st.flat)
    scale_m, _ = moment_scale(chain)
    dtype = st.q.dtype
    slack, rows = st.slack, st.rows  # at st.q, from the step that produced it
    # barrier update (Fiacco-McCormick, core.interior.next_barrier): the subproblem at mu is solved to 10 mu
    mu_rel = next_barrier(st.mu_rel, _errors(chain, st.grad, st.h, st.z, slack, mask,
                                             st.mu_rel * scale_m, rows), options.tol)
    mu = mu_rel * scale_m
    sigma = jnp.where(mask, st.z / slack, 0.0)
    w = st.hess + jnp.diag(sigma[:n] + sigma[n:2 * n])  # G^T diag(z/c) G
    if floor is not None:  # the floor rows: A_f^T diag(z/c) A_f and -sum z_j d^2 y_j
        w = w + rows.T @ (sigma[2 * n:, None] * rows) - _floor_curvature(chain, st.q,
                                                                          st.z[2 * n:])
    g = st.grad - _bound_force(jnp.where(mask, mu / slack, 0.0), rows)
    w, g, jac = _freeze(st.flat, scale_m, w, g, st.jac)
    refl, r, m_full = _reduce(jac, w)
    gq = _apply_qt(refl, g)
    m_yy, m_yz, m_zz = m_full[:3, :3], m_full[:3, 3:], m_full[3:, 3:]
    l0, pd = _cholesky(m_zz)
    shift, l_z = _inertia(m_zz, l0, pd, jnp.asarray(INERTIA_SHIFT * scale_m, dtype))
    p_y = _lower_solve(r, st.h)
    p_z = _cholesky_solve(l_z, -(gq[3:] + m_yz.T @ p_y))
    dlam = _upper_solve(r, -(gq[:3] + m_yy @ p_y + shift * p_y + m_yz @ p_z))
    dq = jnp.where(st.flat, 0.0, _apply_q(refl, jnp.concatenate([p_y, p_z])))
    # the step's own residual in the KKT system, as the dense solve's check
    res_q = w @ dq + shift * dq + jac.T @ dlam + g
    res_h = jac @ dq - st.h
    size_k = jnp.sqrt(jnp.sum(w * w) + 2 * shift * jnp.trace(w) + n * shift ** 2
                      + 2 * jnp.sum(jac * jac))
    size_x = jnp.sqrt(jnp.sum(dq * dq) + jnp.sum(dlam * dlam))
    size_b = jnp.sqrt(jnp.sum(g * g) + jnp.sum(st.h * st.h))
    solve_tol = max(SOLVE_TOL, SOLVE_EPS * float(jnp.finfo(dtype).eps))
    bad_solve = jnp.sqrt(jnp.sum(res_q * res_q) + jnp.sum(res_h * res_h)) > solve_tol * (
        size_k * size_x + size_b)
    rdiag = jnp.abs(jnp.diagonal(r))
    singular = (jnp.min(rdiag) <= SINGULAR_TOL * jnp.max(rdiag)) | bad_solve \
        | ~jnp.all(jnp.isfinite(dq)) | ~jnp.all(jnp.isfinite(dlam))
    dq, dlam = jnp.where(singular, 0.0, dq), jnp.where(singular, 0.0, dlam)
    g_dq = jnp.where(mask, _bound_step(dq, rows), 0.0)
    dz = jnp.where(mask, mu / slack - st.z - sigma * g_dq, 0.0)
    tau = boundary_tau(mu_rel)
    alpha = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                          jnp.finfo(dq.dtype).tiny))
    alpha = jnp.minimum(alpha, fraction_to_boundary(slack, g_dq, tau))
    if floor is not None:  # the heights are nonlinear in q: halve until above the floor
        alpha = halve_until(alpha, lambda a: jnp.all(
            _slack(chain, st.q + a * dq, bounds, mask) > 0))
    alpha_z = fraction_to_boundary(jnp.where(mask, st.z, 1.0), dz, tau)
    q, lam = st.q + alpha * dq, st.lam + alpha * dlam
    slack, rows = _slack(chain, q, bounds, mask), _floor_rows(chain, q, floor)
    z = clip_multipliers(st.z + alpha_z * dz, mu, slack, mask)
    grad, hess, h, jac = lagrangian_derivatives(chain, q, lam, target, axis)
    new = _State(q, lam, z, mu_rel, grad, hess, h, jac, slack, rows,
                 _errors(chain, grad, h, z, slack, mask, 0.0, rows),
                 st.it + 1, singular, st.active, st.flat)
    # The fraction-to-boundary rule keeps c > 0 in exact arithmetic only: where the limits
    # block the target, the iterate presses into them geometrically (c / 100 a step at
    # tau = 0.99) while lam and z grow, until q + alpha dq rounds onto the bound (c = 0,
    # mu / c = inf) or the multipliers overflow, and the next step is NaN. Such a step cannot
    # proceed: it is refused, the last (finite) iterate kept, and the solve ends as singular.
    usable = all_finite(new.q, new.lam, new.z, new.grad, new.hess, new.h, new.jac, new.res) \
        & jnp.all(jnp.where(mask, slack > 0, True))
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(usable, a, b), new,
        st._replace(it=st.it + 1, singular=jnp.asarray(True)))


def _init(chain, target, q0, lam0, axis, bounds, finite, options) -> _State:
    # NaNs kept out of the (idle) loop; options.margin and mu0 as planar/limits.py
    q = into_limits(chain, jnp.where(finite, q0, 0.0), options.margin)
    lam = jnp.where(finite, lam0, 0.0)
    target = jnp.where(finite, target, 0.0)
    _, mask, floor = bounds
    grad, hess, h, jac = lagrangian_derivatives(chain, q, lam, target, axis)
    flat = _flat(chain, grad, hess, jac)
    mask = _task_mask(mask, flat)
    slack = _slack(chain, q, bounds, mask)
    mu_rel = jnp.asarray(options.mu0, q.dtype)
    z = jnp.where(mask, mu_rel * moment_scale(chain)[0] / slack, 0.0)  # on the central path
    rows = _floor_rows(chain, q, floor)
    res = _errors(chain, grad, h, z, slack, mask, 0.0, rows)
    active = finite & _reachable(chain, target, floor)
    if floor is not None:  # a start on or below the floor cannot enter the barrier
        active = active & jnp.all(slack > 0)
    return _State(q, lam, z, mu_rel, grad, hess, h, jac, slack, rows, res, jnp.asarray(0),
                  jnp.asarray(False), active, flat)


def _second_order(hess, jac, fixed, scale, floor):
    """Whether Z^T H Z - floor I is positive definite, Z spanning the null space of J and of
    the rows e_j of the fixed joints (active limits, flat joints): the second-order test of
    the limited problem, as planar/limits.py's, by one Cholesky (no SVD, no eigenvalues).

    That space is the null space of J with its fixed columns zeroed, less the e_j: with H's
    fixed rows and columns replaced by those of scale I the reduced matrix there is block
    diagonal, with Z^T H Z's eigenvalues and scale (> floor). Assumes the other joints'
    columns of J have rank 3 (independent active constraints)."""
    jac = jnp.where(fixed[None, :], 0.0, jac)
    hess = jnp.where(fixed[:, None] | fixed[None, :], jnp.diag(jnp.where(fixed, scale, 0.0)),
                     hess)
    _, _, m_full = _reduce(jac, hess)
    m = hess.shape[0] - 3
    return _cholesky(m_full[3:, 3:] - floor * jnp.eye(m, dtype=hess.dtype))[1]


def tangent_min_eig(rows, hess, null_tol: float = NULL_TOL):
    """Smallest eigenvalue of hess (m, m) on the null space of rows (r, m), by an SVD: the
    right singular vectors whose singular value is at most null_tol times the largest (or
    1) span it; 1 where that space is empty. The second-order test of general inequality
    constraints, whose active rows are not single joints (`_second_order`)."""
    _, sv, vt = jnp.linalg.svd(rows, full_matrices=True)
    sv = jnp.concatenate([sv, jnp.zeros(vt.shape[0] - sv.shape[0], sv.dtype)])
    null = sv <= null_tol * jnp.maximum(sv[0], 1.0)
    red = vt @ hess @ vt.T
    red = jnp.where(null[:, None] & null[None, :], red, jnp.diag(jnp.where(null, 0.0, 1.0)))
    return jnp.linalg.eigvalsh(red)[0]


def _running(st: _State, options: SolverOptions, cap) -> jax.Array:
    return st.active & (st.res > options.tol) & (st.it < cap) & ~st.singular \
        & jnp.isfinite(st.res)


def _finish(chain, target, q0, lam0, st: _State, options, axis, bounds) -> Solution:
    """Status (as `core.solution.Status`) and the returned posture of a finished loop."""
    finite = all_finite(target, q0, lam0)
    scale, _ = moment_scale(chain)
    n, (_, mask, floor) = chain.n, bounds
    mask = _task_mask(mask, st.flat)
    limit_active = mask & (st.z / scale > st.slack)  # planar/limits.py
    flat = st.flat & _flat(chain, st.grad, st.hess, st.jac)
    fixed = limit_active[:n] | limit_active[n:2 * n] | flat
    if floor is None:
        strict = _second_order(st.hess, st.jac, fixed, scale, STRICT_MIN * scale)
    else:  # on the null space of J, of the fixed joints' rows and of the floor's active rows
        hess = st.hess - _floor_curvature(chain, st.q, st.z[2 * n:])
        rows = jnp.concatenate([st.jac, jnp.diag(fixed.astype(hess.dtype)), jnp.where(
            limit_active[2 * n:, None], st.rows, 0.0)])
        strict = tangent_min_eig(rows, hess) > STRICT_MIN * scale
    status = classify(finite, _reachable(chain, target, floor),
                      jnp.isfinite(st.res) & jnp.all(jnp.isfinite(st.q)), st.singular,
                      st.res <= options.tol, strict)
    q = jnp.where(free_joints(chain.joint_limits), wrap_angle(st.q), st.q)
    return Solution(q, st.lam, tilting_moment(chain, st.q, axis), status, st.it, st.res)


def kernel(chain: SpatialChain, options: SolverOptions = SolverOptions(),
           axis: TippingAxis | None = None, floor=None) -> Kernel:
    """One task's loop for `core.batching` (chain, options, axis and floor bound)."""
    axis = lateral_axis() if axis is None else axis
    bounds = _bounds(chain, floor)

    def iterate(target, st, cap):
        return jax.lax.while_loop(lambda s: _running(s, options, cap),
                                  lambda s: _step(chain, target, axis, options, bounds, s), st)

    return Kernel(
        lambda t, q0, lam0: _init(chain, t, q0, lam0, axis, bounds, all_finite(t, q0, lam0),
                                  options),
        lambda st, cap: _running(st, options, cap),
        iterate,
        lambda t, q0, lam0, st: _finish(chain, t, q0, lam0, st, options, axis, bounds),
        options.max_iter)


def newton_solve(chain: SpatialChain, target, q0, lam0, options: SolverOptions = SolverOptions(),
                 axis: TippingAxis | None = None, floor=None) -> Solution:
    """One task (target (3,), start q0 (n,), lam0 (3,)) in one lax.while_loop; vmappable;
    for large batches `newton_solve_batch` avoids waiting on the slowest lane.

    Within `chain.joint_limits` (module docstring; `without_limits` drops them): q0 is first
    moved strictly inside. Status semantics as `core.solution.Status`, CONVERGED also where flat
    joints make the minimum non-strict (module docstring); q is returned with its unlimited
    joints wrapped to [-pi, pi) and its limited ones within [lo, hi]. With `floor` (a
    height y in the base frame) every joint origin stays above that plane (module
    docstring)."""
    return kernel(chain, options, axis, floor).solve(target, q0, lam0)


def lane_block(lanes: int) -> int:
    """Lanes per vmapped block of a batch of `lanes` (`newton_solve_batch`): from 4
    WIDE_BLOCK lanes up, on a machine with more than one core, WIDE_BLOCK, so that XLA:CPU
    runs the step's larger kernels on both cores. spatial11's coin_solve at 2,000 targets
    (2-core AMD EPYC VM, docs/benchmarks.md) took 0.80x the time of 64-lane blocks with the
    other core idle (CPU/wall 1.64 against 1.09), but 1.2x with another process keeping it
    busy and 1.1x pinned to one core; and since a block runs to its slowest lane, at 100
    targets (600 lanes) 512-lane blocks took 1.45x."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return WIDE_BLOCK if lanes >= 4 * WIDE_BLOCK and (cores or 1) > 1 else BLOCK


def newton_solve_batch(chain: SpatialChain, targets, q0, lam0,
                       options: SolverOptions = SolverOptions(), axis: TippingAxis | None = None,
                       first_pass: int = FIRST_PASS, block: int | None = None,
                       tail_step: int | None = TAIL_STEP, floor=None) -> Solution:
    """`vmap(newton_solve)` over tasks (B, 3), starts (B, n) and (B, 3), with the same
    per-task results, but without running every lane to the slowest one
    (`core.batching.solve_batch`: a capped first pass, then only the unfinished lanes, in
    blocks of `block` lanes; None: `lane_block(B)`)."""
    block = lane_block(targets.shape[0]) if block is None else block
    return solve_batch(kernel(chain, options, axis, floor), targets, q0, lam0, first_pass,
                       block=block, tail_step=tail_step)


def solve_lanes(chain: SpatialChain, targets, q0, lam0, options: SolverOptions,
                axis: TippingAxis | None = None, floor=None, first_pass: int = FIRST_PASS,
                block: int | None = None) -> Solution:
    """Newton from every start (T, C, n), (T, C, 3) of every target (T, 3) as one flat batch
    (`newton_solve_batch`, with its first_pass and block): a Solution (T, C, ...)."""
    t, c, n = q0.shape
    flat = newton_solve_batch(chain, jnp.repeat(targets, c, 0), q0.reshape(t * c, n),
                              lam0.reshape(t * c, 3), options, axis, first_pass, block,
                              floor=floor)
    return jax.tree_util.tree_map(lambda x: x.reshape(t, c, *x.shape[1:]), flat)


def solve_candidates(chain: SpatialChain, targets, q0, lam0, options: SolverOptions,
                     axis: TippingAxis | None = None, floor=None, first_pass: int = FIRST_PASS,
                     block: int | None = None) -> Solution:
    """`solve_lanes`, then per target the lowest-eta converged strict minimum
    (`best_candidate`)."""
    return best_candidate(solve_lanes(chain, targets, q0, lam0, options, axis, floor,
                                      first_pass, block))


# --------------------------------------------------------------------- multistart (II.E)


def project_onto_target(chain: SpatialChain, target, q, iterations: int = 25):
    """Damped least-squares IK from posture q (n,) towards the target (3,), each step clipped
    to the limits moved inside (`_inner_box`), so the posture stays inside: the multistart
    pulls its random seeds towards the target with it before Newton. No tipping model."""
    lo, hi = _inner_box(chain)

    def body(_, q):
        _, _, h, jac = lagrangian_derivatives(chain, q, jnp.zeros(3), target)
        dq = jac.T @ solve_symmetric3(jac @ jac.T + 1e-3 * jnp.eye(3), h)
        return jnp.clip(q + dq * jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                                 jnp.finfo(dq.dtype).tiny)),
                        lo, hi)
    return jax.lax.fori_loop(0, iterations, body, q)


def random_postures(chain: SpatialChain, key, n_seeds: int):
    """Uniform joint angles over the limits, (n_seeds, n): over [lo, hi] (at most a 2 pi
    window from lo), from lo or up to hi over 2 pi where one side is unset, and over
    [-pi, pi] where both are."""
    return uniform_in_limits(key, chain.joint_limits, n_seeds)


def multistart_seeds(chain: SpatialChain, target, key, n_seeds: int):
    """The multistart's starts for one target (3,): `random_postures` pulled towards it by
    `project_onto_target`, (n_seeds, n)."""
    return jax.vmap(project_onto_target, (None, None, 0))(chain, target,
                                                          random_postures(chain, key, n_seeds))


def _multistart_starts(chain, target, key, n_seeds, axis):
    q0 = multistart_seeds(chain, target, key, n_seeds)
    return q0, jax.vmap(multiplier_estimate, (None, 0, None))(chain, q0, axis)


def multistart_lanes(chain: SpatialChain, targets, key, n_seeds: int, options: SolverOptions,
                     axis: TippingAxis, floor=None) -> Solution:
    """Every seed of the multistart at every target (T, 3) (`multistart_seeds` from `key`),
    a Solution (T, n_seeds, ...): one lane each of one compacted batch (`solve_lanes`; random
    seeds run 2-60 iterations, and a plain vmap ran every lane to the slowest)."""
    q0, lam0 = map_blocks(lambda t: _multistart_starts(chain, t, key, n_seeds, axis),
                          (targets,), max(1, BLOCK // n_seeds))
    return solve_lanes(chain, targets, q0, lam0, options, axis, floor)


@jax.jit(static_argnames=("n_seeds", "options"))
def _multistart_batch(chain, targets, key, n_seeds, options, axis, floor):
    return best_candidate(multistart_lanes(chain, targets, key, n_seeds, options, axis, floor))


def multistart_solve(chain: SpatialChain, targets, *, n_seeds: int = 128, seed: int = 0,
                     options: SolverOptions = MULTISTART_OPTIONS, chunk: int = 8,
                     progress: bool = False, axis: TippingAxis | None = None,
                     floor=None) -> Solution:
    """Global reference for targets (T, 3), in chunks of `chunk` tasks (NumPy): random
    postures, DLS projection, Newton; the lowest-eta converged minimum wins, within the joint
    limits (seeds, projection and Newton stay inside them) and above `floor` where given
    (seeds with a joint on or below it are left out). Every task uses the same seed stream,
    so a task's result does not depend on its batch."""
    targets = check_targets(targets)
    if n_seeds < 1:
        raise ValueError(f"n_seeds: need at least 1, got {n_seeds}")
    axis = lateral_axis() if axis is None else axis
    key = jax.random.PRNGKey(seed)
    floor = floor_array(floor, targets.dtype)
    return chunked(lambda t: _multistart_batch(chain, t, key, n_seeds, options, axis, floor),
                   targets, chunk, progress, fill=np.nan)


def check_targets(targets) -> np.ndarray:
    """Targets (T, 3) as a NumPy array of JAX's float type (ValueError naming `targets`):
    on the host, where `chunked` slices them (a device array would go there and back)."""
    targets = np.asarray(targets, dtype=jnp.result_type(float))
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets: expected shape (T, 3), got {targets.shape}")
    return targets
