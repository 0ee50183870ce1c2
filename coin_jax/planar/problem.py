"""The constrained problem (eq 3) and its Lagrangian (eq 7).

min_q eta(q)  s.t.  h(q) = P_d - FK(q) = 0,   L(q, lam) = eta(q) - lam^T h(q).

In absolute angles every link enters only through its own angle, so the Hessian of L in q is
diagonal (docs/design.md, fact 6); `lagrangian_derivatives` returns it in closed form. The generic
`lagrangian` is what autodiff-based checks (audits, tests) differentiate.
"""

import jax.numpy as jnp
import numpy as np

from .arm import PlanarArm
from .kinematics import forward_kinematics
from .moment import moment_coefficients, tilting_moment

CURVATURE_FLOOR = 1e-12  # smallest |d2L/dq2| the Newton step divides by, x moment_scale


def constraint(arm: PlanarArm, q, target):
    """h(q) = P_d - FK(q), shape (..., 2) (eq 3)."""
    return target - forward_kinematics(arm, q)


def lagrangian(arm: PlanarArm, q, lam, target):
    """L(q, lam) = eta(q) - lam^T h(q) (eq 7)."""
    return tilting_moment(arm, q) - jnp.sum(lam * constraint(arm, q, target), -1)


def lagrangian_derivatives(arm: PlanarArm, cos_q, sin_q, lam):
    """Gradient and diagonal Hessian of L in q from the link directions (cos q, sin q).

    dL/dq_i   = -(A_i + lam_1 l_i) sin q_i + lam_2 l_i cos q_i
    d2L/dq_i2 = -(A_i + lam_1 l_i) cos q_i - lam_2 l_i sin q_i
    """
    a = moment_coefficients(arm) + lam[..., :1] * arm.link_lengths
    b = lam[..., 1:] * arm.link_lengths
    return -a * sin_q + b * cos_q, -a * cos_q - b * sin_q


def kkt_residual(arm: PlanarArm, q, lam, target):
    """Scaled infinity norm of the KKT conditions [grad_q L; h].

    The gradient is divided by `moment_scale` (kg m) and h by the reach sum(l_i) (m), so
    one dimensionless tolerance serves arms of any size and mass.
    """
    grad, _ = lagrangian_derivatives(arm, jnp.cos(q), jnp.sin(q), lam)
    h = constraint(arm, q, target)
    return jnp.maximum(jnp.max(jnp.abs(grad), -1) / moment_scale(arm),
                       jnp.max(jnp.abs(h), -1) / jnp.sum(arm.link_lengths, -1))


def moment_scale(arm: PlanarArm):
    """Total mass times reach: a bound on |eta| (kg m), positive for every valid arm."""
    return jnp.abs(jnp.sum(arm.link_masses, -1)) * jnp.sum(arm.link_lengths, -1)


def multiplier_estimate(arm: PlanarArm, q):
    """Least-squares multipliers at q: argmin_lam |grad eta + J^T lam| (first-order estimate).

    The warm start uses this rather than the training multipliers: eta is not invariant under
    the rotation, so the rotated posture's own best multipliers give the smallest initial
    stationarity residual.
    """
    c, s = jnp.cos(q), jnp.sin(q)
    grad_eta = -moment_coefficients(arm) * s
    jx, jy = -arm.link_lengths * s, arm.link_lengths * c  # rows of J = dFK/dq
    # normal equations (J J^T) lam = -J grad_eta, 2x2
    sxx, sxy, syy = jnp.sum(jx * jx, -1), jnp.sum(jx * jy, -1), jnp.sum(jy * jy, -1)
    rx, ry = -jnp.sum(jx * grad_eta, -1), -jnp.sum(jy * grad_eta, -1)
    det = sxx * syy - sxy ** 2
    tiny = jnp.finfo(det.dtype).tiny  # smallest normal number (1e-300 is 0 in float32)
    det = jnp.where(jnp.abs(det) > tiny, det, tiny)
    return jnp.stack([(syy * rx - sxy * ry) / det, (sxx * ry - sxy * rx) / det], -1)


def reduced_hessian_is_pd(arm: PlanarArm, q, lam):
    """Second-order test: is Z^T H Z positive definite (Z spanning the null space of dh/dq)?

    With H = diag(d) nonsingular, Haynsworth's inertia theorem on the KKT matrix
    [H J^T; J 0] gives: Z^T H Z > 0 iff S = J H^-1 J^T has exactly as many negative
    eigenvalues as d has negative entries (at most m = 2). O(n), no eigensolver; the audit
    module checks it against an explicit Z^T H Z.
    """
    return reduced_hessian_is_pd_at(arm, jnp.cos(q), jnp.sin(q), lam)


def reduced_hessian_is_pd_at(arm: PlanarArm, cos_q, sin_q, lam):
    """`reduced_hessian_is_pd` from the link directions (cos q, sin q): no sin/cos."""
    _, d = lagrangian_derivatives(arm, cos_q, sin_q, lam)
    jx, jy = -arm.link_lengths * sin_q, arm.link_lengths * cos_q
    sxx, sxy, syy = (jnp.sum(u * v / d, -1) for u, v in ((jx, jx), (jx, jy), (jy, jy)))
    return kkt_inertia_is_correct(d, sxx, sxy, syy) & jnp.all(d != 0, -1)


def kkt_inertia_is_correct(d, sxx, sxy, syy):
    """The Haynsworth test above from the diagonal d and the Schur complement S (2x2)."""
    det, trace = sxx * syy - sxy ** 2, sxx + syy
    n_neg_s = jnp.where(det < 0, 1, jnp.where(trace < 0, 2, 0))
    return (jnp.sum(d < 0, -1) == n_neg_s) & (det != 0)


def target_reachable(arm: PlanarArm, target):
    """|P| inside the arm's closed annulus (with a round-off margin)."""
    lengths = arm.link_lengths
    r = jnp.linalg.norm(target, axis=-1)
    r_max = jnp.sum(lengths, -1)
    r_min = jnp.maximum(0.0, 2 * jnp.max(lengths, -1) - r_max)
    return (r <= r_max * (1 + 1e-12)) & (r >= r_min * (1 - 1e-12))


def random_targets(arm: PlanarArm, n: int, seed: int = 0):
    """n targets (n, 2) uniform in area over the reachable annulus, kept 0.1 % inside both
    boundaries (where the arm is singular); NumPy, reproducible from `seed`."""
    rng = np.random.default_rng(seed)
    lo, hi = arm.inner_reach * 1.001, arm.reach * 0.999
    r = np.sqrt(rng.uniform(lo ** 2, hi ** 2, n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)
