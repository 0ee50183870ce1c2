"""Spatial kinematics, tilting moment and Lagrangian (eq 1-3, 7 with m = 3).

The Hessian is in closed form (`lagrangian_derivatives`), and so are the floor's rows and
curvature (`height_derivatives`); autodiff of the kinematics is their test reference.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .chain import SpatialChain


class TippingAxis(NamedTuple):
    """The line about which the base tips: a point and a unit direction (base frame)."""

    point: jax.Array      # (3,) m
    direction: jax.Array  # (3,)


def lateral_axis() -> TippingAxis:
    """The default: the lateral z-axis through the base origin (the planar case). NumPy
    constants: building device arrays cost half a millisecond per `coin_solve` call."""
    return TippingAxis(np.zeros(3), np.array([0.0, 0.0, 1.0]))


def _cross_matrix(a):
    """K with K v = a x v, (..., 3, 3) for a (..., 3)."""
    zero = jnp.zeros_like(a[..., 0])
    return jnp.stack([jnp.stack([zero, -a[..., 2], a[..., 1]], -1),
                      jnp.stack([a[..., 2], zero, -a[..., 0]], -1),
                      jnp.stack([-a[..., 1], a[..., 0], zero], -1)], -2)


def axis_rotation(axis, angle):
    """Rodrigues: rotation by `angle` about the unit vector `axis`, (3, 3)."""
    k = _cross_matrix(axis)
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def _rotate(rot, v):
    """rot @ v for rotations (..., 3, 3) and vectors (..., 3), as products and a sum of three
    terms: XLA:CPU fuses those with their neighbours, where every matrix-vector dot is a
    kernel of its own, with an LLVM compile of its own (docs/benchmarks.md)."""
    return jnp.sum(rot * v[..., None, :], -1)


def _joint_terms(chain: SpatialChain):
    """(R0, R0 K, R0 K^2) per joint, (n, 3, 3) each: R0 the fixed rotation, K the axis's cross
    matrix, so that joint i turns by R0 axis_rotation(a, q) = R0 + sin q R0 K + (1 - cos q)
    R0 K^2 (Rodrigues). They depend on the chain alone, not on q."""
    k = _cross_matrix(chain.axes)
    r0_k = chain.origin_rot @ k
    return chain.origin_rot, r0_k, r0_k @ k


def joint_frames(chain: SpatialChain, q):
    """Moved frame of every joint in the base frame (eq 2): rotations (n, 3, 3), origins (n, 3).
    One posture q (n,); vmap for batches. One 3 x 3 product per joint: the joint's fixed
    rotation is composed with its axis terms beforehand (`_joint_terms`)."""
    r0, r0_k, r0_kk = _joint_terms(chain)
    turn = r0 + jnp.sin(q)[:, None, None] * r0_k + (1.0 - jnp.cos(q))[:, None, None] * r0_kk
    rots = [turn[0]]
    for i in range(1, chain.n):  # n is static: an unrolled chain product
        rots.append(rots[-1] @ turn[i])
    rots = jnp.stack(rots)
    # origin i = sum_{j <= i} R_{j-1} origin_xyz[j] (R_{-1} = I): one batched rotation and a
    # cumulative sum, where a rotation per joint ended a fused kernel per joint
    before = jnp.concatenate([jnp.eye(3, dtype=rots.dtype)[None], rots[:-1]])
    return rots, jnp.cumsum(_rotate(before, chain.origin_xyz), 0)


def joint_heights(chain: SpatialChain, q):
    """The joint origins' heights y_j(q) in the base frame, (n,) m: what a floor bounds."""
    return joint_frames(chain, q)[1][:, 1]


def forward_kinematics(chain: SpatialChain, q):
    """Tip position P(q), (3,)."""
    return _tip_position(chain, *joint_frames(chain, q))


def _tip_position(chain: SpatialChain, rots, poss):
    """The tip position from the joint frames (`joint_frames`)."""
    return poss[-1] + _rotate(rots[-1], chain.tip_xyz)


def tip_transform(chain: SpatialChain, q):
    """Homogeneous 4x4 pose of the tip frame (the last joint's orientation)."""
    rots, poss = joint_frames(chain, q)
    top = jnp.concatenate([rots[-1], _tip_position(chain, rots, poss)[:, None]], 1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]])], 0)


def com_positions(chain: SpatialChain, q):
    """COM of every link in the base frame, (n, 3)."""
    rots, poss = joint_frames(chain, q)
    return poss + _rotate(rots, chain.link_coms)


def joint_axes_world(chain: SpatialChain, q):
    """Every joint's axis in the base frame, (n, 3)."""
    rots, _ = joint_frames(chain, q)
    return _rotate(rots, chain.axes)


def moment_vector(chain: SpatialChain, q, point=None):
    """Eq 1 as a 3-vector about `point` (kg m): the weights sum_i (r_i - point) x (-M_i y),
    the external tip force (r_tip - point) x F_tip and the external moment."""
    point = jnp.zeros(3) if point is None else point
    rots, poss = joint_frames(chain, q)
    coms = poss + _rotate(rots, chain.link_coms)
    tip = _tip_position(chain, rots, poss)
    r = jnp.concatenate([chain.base_com[None], coms, tip[None]]) - point
    m = jnp.concatenate([chain.base_mass[None], chain.link_masses])
    forces = jnp.concatenate([-m[:, None] * jnp.array([0.0, 1.0, 0.0]), chain.tip_force[None]])
    return jnp.sum(jnp.cross(r, forces), 0) + chain.external_moment


def tilting_moment(chain: SpatialChain, q, axis: TippingAxis | None = None):
    """Scalar eta: minus the moment of eq 1 about the tipping axis, so that for the lateral
    axis eta = sum_i M_i x_Gi, the planar eta of eq 1 and eq 6 (forward lean is positive)."""
    axis = lateral_axis() if axis is None else axis
    return -jnp.dot(axis.direction, moment_vector(chain, q, axis.point))


def constraint(chain: SpatialChain, q, target):
    """h(q) = P_d - FK(q), (3,) (eq 3)."""
    return target - forward_kinematics(chain, q)


def lagrangian(chain: SpatialChain, q, lam, target, axis: TippingAxis | None = None):
    """L = eta - lam^T h (eq 7)."""
    return tilting_moment(chain, q, axis) - jnp.dot(lam, constraint(chain, q, target))


def lagrangian_derivatives(chain: SpatialChain, q, lam, target, axis: TippingAxis | None = None):
    """grad_q L (n,), Hessian (n, n), h (3,) and J = dFK/dq (3, n) in closed form.

    L = sum_k c_k . r_k + const is linear in points fixed to the links: the COMs with
    c_k = M_k (y x u) (eta, u the tipping axis) and the tip with c = lam + u x F_tip (eq 7
    and the tip force's moment -u . (r x F) = r . (u x F)). With a_i,
    o_i joint i's world axis and origin, dr/dq_i = a_i x (r - o_i) for every point beyond
    joint i, and for i <= j, with F_j = sum_{k>=j} c_k and S_j = sum_{k>=j} r_k c_k^T:
        dL/dq_j = a_j . (m_j - o_j x F_j),  m_j = sum_{k>=j} r_k x c_k
        H_ij = a_i . (S_j a_j - o_j (a_j . F_j)) - (a_i . a_j)(tr S_j - o_j . F_j).
    Every COM weight points along w = y x u, so S_j = P_j w^T + r_tip c_tip^T with
    P_j = sum_{k>=j} M_k r_k: O(n) vectors and one (n, n) product, no (n, 3, 3) sums.
    `lagrangian` is the autodiff reference (tests)."""
    axis = lateral_axis() if axis is None else axis
    rots, origins = joint_frames(chain, q)
    return _derivatives_from_frames(chain, rots, origins, lam, target, axis)


def _derivatives_from_frames(chain, rots, origins, lam, target, axis):
    """`lagrangian_derivatives` from the joint frames (rots (n, 3, 3), origins (n, 3))."""
    a = _rotate(rots, chain.axes)
    coms = origins + _rotate(rots, chain.link_coms)
    tip = _tip_position(chain, rots, origins)
    w = jnp.cross(jnp.array([0.0, 1.0, 0.0], a.dtype), axis.direction)
    c_tip = lam + jnp.cross(axis.direction, chain.tip_force)
    mass_j = jnp.cumsum(chain.link_masses[::-1])[::-1]                        # (n,)
    p_j = jnp.cumsum((chain.link_masses[:, None] * coms)[::-1], 0)[::-1]      # (n, 3)
    f_j = mass_j[:, None] * w + c_tip                                         # (n, 3)
    m_j = jnp.cross(p_j, w) + jnp.cross(tip, c_tip)
    grad = jnp.sum(a * (m_j - jnp.cross(origins, f_j)), -1)
    a_f = jnp.sum(a * f_j, -1)
    b = p_j * (a @ w)[:, None] + tip * (a @ c_tip)[:, None] - origins * a_f[:, None]
    t = p_j @ w + jnp.dot(tip, c_tip) - jnp.sum(origins * f_j, -1)
    jac = jnp.cross(a, tip - origins).T
    return grad, _hessian(a, b, t), target - tip, jac


def _hessian(a, b, t):
    """The symmetric (n, n) with H_ij = a_i . b_j - (a_i . a_j) t_j for i <= j (a, b (n, 3),
    t (n,)): the Hessian of sum_p c_p . r_p over points r_p fixed beyond their joints, with
    b_j = sum_p (r_p - o_j)(c_p . a_j) and t_j = sum_p c_p . (r_p - o_j) over the points
    beyond joint j, since d^2 r / dq_i dq_j = a_i x (a_j x (r - o_j)) for i <= j."""
    u = a @ b.T - (a @ a.T) * t[None, :]
    upper = jnp.arange(a.shape[0])[:, None] <= jnp.arange(a.shape[0])[None, :]
    return jnp.where(upper, u, u.T)


def _height_rows(chain: SpatialChain, q):
    """The joint origins (n, 3), the joint axes a (n, 3) in the base frame, and the heights'
    Jacobian dy/dq (n, n): origin j moves with the joints before it, do_j/dq_i = a_i x
    (o_j - o_i) for i < j."""
    rots, origins = joint_frames(chain, q)
    a = _rotate(rots, chain.axes)
    lower = jnp.arange(chain.n)[:, None] > jnp.arange(chain.n)[None, :]  # row j, column i < j
    rows = jnp.where(lower, jnp.cross(a[None, :, :], origins[:, None, :] - origins[None, :, :])[
        ..., 1], 0.0)
    return origins, a, rows


def height_rows(chain: SpatialChain, q):
    """The joint origins' heights y (n,) m in the base frame and their Jacobian dy/dq (n, n),
    in closed form (`height_derivatives` without the curvature): the floor's rows."""
    origins, _, rows = _height_rows(chain, q)
    return origins[:, 1], rows


def height_derivatives(chain: SpatialChain, q, weights):
    """`height_rows` and the Hessian of weights . y (n, n) (weights (n,)), in closed form:
    with D_j = sum_{k>j} weights_k (o_k - o_j), `_hessian` has b_j = D_j (a_j)_y,
    t_j = (D_j)_y. The floor's rows and curvature (spatial/newton.py)."""
    origins, a, rows = _height_rows(chain, q)
    beyond = jnp.cumsum((weights[:, None] * origins)[::-1], 0)[::-1] - weights[:, None] * origins
    mass = jnp.cumsum(weights[::-1])[::-1] - weights
    d = beyond - mass[:, None] * origins
    return origins[:, 1], rows, _hessian(a, d * a[:, 1:2], d[:, 1])


def moment_scale(chain: SpatialChain):
    """Total mass times reach (kg m): the gradient scale of the KKT residual."""
    reach = jnp.sum(jnp.linalg.norm(chain.origin_xyz[1:], axis=-1)) + jnp.linalg.norm(chain.tip_xyz)
    return (jnp.sum(chain.link_masses) + chain.base_mass) * reach, reach


def multiplier_estimate(chain: SpatialChain, q, axis: TippingAxis | None = None):
    """Least-squares lam at q: argmin |grad eta + J^T lam| (J = dFK/dq)."""
    g, _, _, jac = lagrangian_derivatives(chain, q, jnp.zeros(3), jnp.zeros(3), axis)
    return -solve_symmetric3(jac @ jac.T + 1e-14 * jnp.eye(3), jac @ g)


def solve_symmetric3(a, b):
    """x with a x = b, a symmetric (3, 3), by Cramer's rule: under vmap a LAPACK solve runs
    one matrix at a time (5 us per start on spatial11), this fuses."""
    c0, c1, c2 = a
    adjugate = jnp.stack([jnp.cross(c1, c2), jnp.cross(c2, c0), jnp.cross(c0, c1)])
    return adjugate @ b / jnp.dot(c0, adjugate[0])


def target_reachable(chain: SpatialChain, target):
    """False where |P - joint 1| exceeds the reach bound: decidably unreachable."""
    _, reach = moment_scale(chain)
    return jnp.linalg.norm(target - chain.origin_xyz[0]) <= reach * (1 + 1e-12)


def reduced_hessian_min_eig(chain: SpatialChain, q, lam, target, axis=None):
    """Smallest eigenvalue of Z^T H Z, Z spanning the null space of dh/dq (second-order test)."""
    _, hess, _, jac = lagrangian_derivatives(chain, q, lam, target, axis)
    z = jnp.linalg.svd(jac, full_matrices=True)[2][3:].T  # (n, n - 3)
    return jnp.linalg.eigvalsh(z.T @ hess @ z)[0]
