"""Spatial COIN (paper II.F, last paragraph, Fig 7): serial chains of revolute joints in 3-D.

Frames (DESIGN.md): x forward, y up, z lateral, gravity along -y; eta is normalised by g.
Joint i sits at `origin_xyz[i]` in the frame of joint i-1 (the base frame for i = 0), its
frame is turned by `origin_rot[i]` and then by the joint angle q_i about `axes[i]` (a unit
vector in its own frame); link i (mass, COM, inertia) is fixed to joint i's moved frame and
the tip point `tip_xyz` to the last one. q are the relative joint angles of a real robot.

The problem is eq 3 with m = 3: min eta(q) s.t. h(q) = P_d - FK(q) = 0, solved by Newton on
the KKT system of eq 7, here dense ((n+3) x (n+3)): in relative angles the Hessian is not
diagonal, so the planar O(n) Schur trick (DESIGN.md fact 6) does not apply. The Hessian is in
closed form (`lagrangian_derivatives`); autodiff of `lagrangian` is its test reference.

The COIN warm start (Fig 7) turns the x-axis training posture by a pitch beta and a yaw
gamma about the COIN centre, where the first joint's vertical (yaw) axis meets the second
joint's horizontal (pitch) axis; a chain without that pair cannot use it (`coin_centre`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .kinematics import wrap_angle
from .multistart import best_of, best_candidate
from .newton import Solution, SolverOptions, Status
from .training import PolyFit, _find_jumps, _fit_segments, evaluate_fit

MIN_JOINTS = 4  # a spatial position task (m = 3) needs n >= 4 to be redundant
UP = np.array([0.0, 1.0, 0.0])
GEOMETRY_TOL = 1e-9  # relative tolerance of the yaw/pitch axis tests
SAME_ETA_TOL = 1e-6  # kg m: a continued sample this close to the multistart eta keeps the branch
INERTIA_SHIFT = 1e-2  # smallest Hessian shift of the inertia correction, times moment_scale


# ----------------------------------------------------------------------------- model
@dataclasses.dataclass(frozen=True)
class SpatialChain:
    """A serial chain of n revolute joints; array shapes in the comments.

    Arrays are traced (one compiled solve serves every chain with the same n); names are
    static. Build one with `SpatialChain.create`, which validates.
    """

    origin_xyz: jax.Array     # (n, 3) joint i's position in joint i-1's frame, m
    origin_rot: jax.Array     # (n, 3, 3) joint i's fixed rotation from joint i-1's frame
    axes: jax.Array           # (n, 3) unit joint axes in their own frames
    link_masses: jax.Array    # (n,) kg
    link_coms: jax.Array      # (n, 3) COM of link i in joint i's frame, m
    link_inertias: jax.Array  # (n, 3, 3) about the COM, in joint i's frame, kg m^2
    joint_limits: jax.Array   # (n, 2) [lo, hi], rad; +-inf when unbounded
    tip_xyz: jax.Array        # (3,) tip point in the last joint's frame, m
    base_mass: jax.Array      # () fixed mass of the base link, kg (a constant moment)
    base_com: jax.Array       # (3,) its COM in the base frame, m
    name: str = "chain"
    joint_names: tuple = ()

    @property
    def n(self) -> int:
        return self.axes.shape[-2]

    @property
    def total_mass(self) -> float:
        return float(np.sum(np.asarray(self.link_masses)) + float(self.base_mass))

    @property
    def reach(self) -> float:
        """Upper bound of |tip - joint 1|: the sum of the joint-to-joint offsets."""
        return float(np.sum(np.linalg.norm(np.asarray(self.origin_xyz)[1:], axis=-1))
                     + np.linalg.norm(np.asarray(self.tip_xyz)))

    @classmethod
    def create(cls, origin_xyz, axes, link_masses, link_coms, tip_xyz, origin_rot=None,
               link_inertias=None, joint_limits=None, base_mass=0.0, base_com=(0.0, 0.0, 0.0),
               name: str = "chain", joint_names=None) -> "SpatialChain":
        """Validate (before any tracing) and build; errors name the joint or link."""
        axes = _array("axes", axes, (None, 3))
        n = axes.shape[0]
        if n < MIN_JOINTS:
            raise ValueError(f"axes: need at least {MIN_JOINTS} joints for a redundant spatial "
                             f"position task, got {n}")
        names = tuple(joint_names) if joint_names is not None else tuple(
            f"joint{i + 1}" for i in range(n))
        if len(names) != n or not all(isinstance(s, str) and s for s in names):
            raise ValueError(f"joint_names: expected {n} non-empty strings, got {names!r}")
        origin_xyz = _array("origin_xyz", origin_xyz, (n, 3))
        rot = np.tile(np.eye(3), (n, 1, 1)) if origin_rot is None else _array(
            "origin_rot", origin_rot, (n, 3, 3))
        masses = _array("link_masses", link_masses, (n,))
        coms = _array("link_coms", link_coms, (n, 3))
        inertia = np.zeros((n, 3, 3)) if link_inertias is None else _array(
            "link_inertias", link_inertias, (n, 3, 3))
        limits = np.tile([-np.inf, np.inf], (n, 1)) if joint_limits is None else np.asarray(
            joint_limits, dtype=float)
        if limits.shape != (n, 2) or np.any(np.isnan(limits)):
            raise ValueError(f"joint_limits: expected {n} pairs [lo, hi], got {limits.tolist()}")
        for i, joint in enumerate(names):
            where = f"joint {joint!r} (index {i})"
            norm = np.linalg.norm(axes[i])
            if norm < 1e-12:
                raise ValueError(f"{where}: axis must be nonzero, got {axes[i].tolist()}")
            axes[i] = axes[i] / norm
            if not np.allclose(rot[i] @ rot[i].T, np.eye(3), atol=1e-6) or np.linalg.det(rot[i]) < 0:
                raise ValueError(f"{where}: origin_rot is not a rotation matrix")
            if masses[i] < 0:
                raise ValueError(f"link of {where}: mass must be non-negative, got {masses[i]}")
            if not np.allclose(inertia[i], inertia[i].T, atol=1e-9) or \
                    np.min(np.linalg.eigvalsh(inertia[i])) < -1e-9:
                raise ValueError(f"link of {where}: inertia must be symmetric positive "
                                 "semi-definite")
            if limits[i, 0] >= limits[i, 1]:
                raise ValueError(f"{where}: joint limits need lo < hi, got {limits[i].tolist()}")
        base_mass = float(base_mass)
        if not np.isfinite(base_mass) or base_mass < 0:
            raise ValueError(f"base_mass: must be finite and non-negative, got {base_mass}")
        if masses.sum() <= 0:
            raise ValueError("link_masses: at least one link must have positive mass")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: must be a non-empty string, got {name!r}")
        return cls(*(jnp.asarray(a) for a in (origin_xyz, rot, axes, masses, coms, inertia,
                                              limits, _array("tip_xyz", tip_xyz, (3,)),
                                              base_mass, _array("base_com", base_com, (3,)))),
                   name=name, joint_names=names)


jax.tree_util.register_dataclass(
    SpatialChain, data_fields=["origin_xyz", "origin_rot", "axes", "link_masses", "link_coms",
                               "link_inertias", "joint_limits", "tip_xyz", "base_mass",
                               "base_com"],
    meta_fields=["name", "joint_names"])


def _array(field, value, shape):
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected numbers, got {value!r}") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise ValueError(f"{field}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: values must be finite")
    return arr


# ------------------------------------------------------------- kinematics and moment (eq 1-2)
class TippingAxis(NamedTuple):
    """The line about which the base tips: a point and a unit direction (base frame)."""

    point: jax.Array      # (3,) m
    direction: jax.Array  # (3,)


def lateral_axis() -> TippingAxis:
    """The default: the lateral z-axis through the base origin (the planar case)."""
    return TippingAxis(jnp.zeros(3), jnp.array([0.0, 0.0, 1.0]))


def axis_rotation(axis, angle):
    """Rodrigues: rotation by `angle` about the unit vector `axis`, (3, 3)."""
    k = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def joint_frames(chain: SpatialChain, q):
    """Moved frame of every joint in the base frame (eq 2): rotations (n, 3, 3), origins (n, 3).
    One posture q (n,); vmap for batches."""
    rot, pos = jnp.eye(3), jnp.zeros(3)
    rots, poss = [], []
    for i in range(chain.n):  # n is static: an unrolled chain product
        pos = pos + rot @ chain.origin_xyz[i]
        rot = rot @ chain.origin_rot[i] @ axis_rotation(chain.axes[i], q[i])
        rots.append(rot)
        poss.append(pos)
    return jnp.stack(rots), jnp.stack(poss)


def forward_kinematics(chain: SpatialChain, q):
    """Tip position P(q), (3,)."""
    rots, poss = joint_frames(chain, q)
    return poss[-1] + rots[-1] @ chain.tip_xyz


def tip_transform(chain: SpatialChain, q):
    """Homogeneous 4x4 pose of the tip frame (the last joint's orientation)."""
    rots, poss = joint_frames(chain, q)
    top = jnp.concatenate([rots[-1], (poss[-1] + rots[-1] @ chain.tip_xyz)[:, None]], 1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]])], 0)


def com_positions(chain: SpatialChain, q):
    """COM of every link in the base frame, (n, 3)."""
    rots, poss = joint_frames(chain, q)
    return poss + jnp.einsum("nij,nj->ni", rots, chain.link_coms)


def joint_axes_world(chain: SpatialChain, q):
    """Every joint's axis in the base frame, (n, 3)."""
    rots, _ = joint_frames(chain, q)
    return jnp.einsum("nij,nj->ni", rots, chain.axes)


def moment_vector(chain: SpatialChain, q, point=None):
    """Eq 1 as a 3-vector: sum_i (r_i - point) x (-M_i y), the weights' moment (kg m)."""
    point = jnp.zeros(3) if point is None else point
    r = jnp.concatenate([chain.base_com[None], com_positions(chain, q)]) - point
    m = jnp.concatenate([chain.base_mass[None], chain.link_masses])
    weight = -m[:, None] * jnp.array([0.0, 1.0, 0.0])
    return jnp.sum(jnp.cross(r, weight), 0)


def tilting_moment(chain: SpatialChain, q, axis: TippingAxis | None = None):
    """Scalar eta: minus the weights' moment about the tipping axis, so that for the lateral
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
    c_k = M_k (y x u) (eta, u the tipping axis) and the tip with c = lam (eq 7). With a_i,
    o_i joint i's world axis and origin, dr/dq_i = a_i x (r - o_i) for every point beyond
    joint i, and for i <= j, with F_j = sum_{k>=j} c_k and S_j = sum_{k>=j} r_k c_k^T:
        dL/dq_j = a_j . (m_j - o_j x F_j),  m_j = sum_{k>=j} r_k x c_k
        H_ij = a_i . (S_j a_j - o_j (a_j . F_j)) - (a_i . a_j)(tr S_j - o_j . F_j).
    `lagrangian` is the autodiff reference (tests)."""
    axis = lateral_axis() if axis is None else axis
    rots, origins = joint_frames(chain, q)
    a = jnp.einsum("nij,nj->ni", rots, chain.axes)
    coms = origins + jnp.einsum("nij,nj->ni", rots, chain.link_coms)
    tip = origins[-1] + rots[-1] @ chain.tip_xyz
    w = jnp.cross(jnp.array([0.0, 1.0, 0.0]), axis.direction)
    c = chain.link_masses[:, None] * w
    s_link = jnp.einsum("ni,nj->nij", coms, c).at[-1].add(jnp.outer(tip, lam))
    f_link = c.at[-1].add(lam)
    s_j = jnp.cumsum(s_link[::-1], 0)[::-1]
    f_j = jnp.cumsum(f_link[::-1], 0)[::-1]
    m_j = jnp.stack([s_j[:, 1, 2] - s_j[:, 2, 1], s_j[:, 2, 0] - s_j[:, 0, 2],
                     s_j[:, 0, 1] - s_j[:, 1, 0]], -1)
    grad = jnp.sum(a * (m_j - jnp.cross(origins, f_j)), -1)
    b = jnp.einsum("nij,nj->ni", s_j, a) - origins * jnp.sum(a * f_j, -1)[:, None]
    t = jnp.trace(s_j, axis1=1, axis2=2) - jnp.sum(origins * f_j, -1)
    u = a @ b.T - (a @ a.T) * t[None, :]
    hess = jnp.triu(u) + jnp.triu(u, 1).T
    jac = jnp.cross(a, tip - origins).T
    return grad, hess, target - tip, jac


def moment_scale(chain: SpatialChain):
    """Total mass times reach (kg m): the gradient scale of the KKT residual."""
    reach = jnp.sum(jnp.linalg.norm(chain.origin_xyz[1:], axis=-1)) + jnp.linalg.norm(chain.tip_xyz)
    return (jnp.sum(chain.link_masses) + chain.base_mass) * reach, reach


def multiplier_estimate(chain: SpatialChain, q, axis: TippingAxis | None = None):
    """Least-squares lam at q: argmin |grad eta + J^T lam| (J = dFK/dq)."""
    g, _, _, jac = lagrangian_derivatives(chain, q, jnp.zeros(3), jnp.zeros(3), axis)
    return -jnp.linalg.solve(jac @ jac.T + 1e-14 * jnp.eye(3), jac @ g)


def target_reachable(chain: SpatialChain, target):
    """False where |P - joint 1| exceeds the reach bound: decidably unreachable."""
    _, reach = moment_scale(chain)
    return jnp.linalg.norm(target - chain.origin_xyz[0]) <= reach * (1 + 1e-12)


def reduced_hessian_min_eig(chain: SpatialChain, q, lam, target, axis=None):
    """Smallest eigenvalue of Z^T H Z, Z spanning the null space of dh/dq (second-order test)."""
    _, hess, _, jac = lagrangian_derivatives(chain, q, lam, target, axis)
    z = jnp.linalg.svd(jac, full_matrices=True)[2][3:].T  # (n, n - 3)
    return jnp.linalg.eigvalsh(z.T @ hess @ z)[0]


# ------------------------------------------------------------------ Newton on the KKT system
class _State(NamedTuple):
    q: jax.Array
    lam: jax.Array
    res: jax.Array
    it: jax.Array
    singular: jax.Array
    active: jax.Array


def _residual(chain, target, axis, q, lam):
    scale, reach = moment_scale(chain)
    grad, _, h, _ = lagrangian_derivatives(chain, q, lam, target, axis)
    return jnp.maximum(jnp.max(jnp.abs(grad)) / scale, jnp.max(jnp.abs(h)) / reach)


def _step(chain, target, axis, options, st: _State) -> _State:
    """Dense Newton step on [[H, J^T], [J, 0]] [dq; dlam] = [-grad L; h] (eq 7).

    Inertia correction (DESIGN.md fact 5): where the reduced Hessian Z^T H Z has an
    eigenvalue <= 0, H is shifted by sigma I (shifting Z^T H Z by sigma, Z orthonormal) so
    that the tangential step descends; at a strict minimum sigma = 0 and the step is plain
    Newton (quadratic convergence). Without it Newton from random 11-joint postures ends on
    saddles almost every time."""
    n = chain.n
    grad, hess, h, jac = lagrangian_derivatives(chain, st.q, st.lam, target, axis)
    _, sv, vt = jnp.linalg.svd(jac, full_matrices=True)
    z = vt[3:].T
    lam_min = jnp.linalg.eigvalsh(z.T @ hess @ z)[0]
    scale_m, _ = moment_scale(chain)
    sigma = jnp.where(lam_min > 0, 0.0, INERTIA_SHIFT * scale_m - 2.0 * lam_min)
    hess = hess + sigma * jnp.eye(n)
    kkt = jnp.block([[hess, jac.T], [jac, jnp.zeros((3, 3))]])
    rhs = jnp.concatenate([-grad, h])
    x = jnp.linalg.solve(kkt, rhs)
    bad_solve = jnp.linalg.norm(kkt @ x - rhs) > 1e-8 * (
        jnp.linalg.norm(kkt) * jnp.linalg.norm(x) + jnp.linalg.norm(rhs))
    singular = (sv[-1] <= 1e-10 * sv[0]) | ~jnp.all(jnp.isfinite(x)) | bad_solve
    dq, dlam = x[:n], x[n:]
    scale = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)), 1e-300))
    scale = jnp.where(singular, 0.0, scale)  # keep the last iterate on a singular step
    q, lam = st.q + scale * dq, st.lam + scale * dlam
    return _State(q, lam, _residual(chain, target, axis, q, lam), st.it + 1, singular, st.active)


def newton_solve(chain: SpatialChain, target, q0, lam0, options: SolverOptions = SolverOptions(),
                 axis: TippingAxis | None = None) -> Solution:
    """One task (target (3,), start q0 (n,), lam0 (3,)) in one lax.while_loop; vmappable.
    Status semantics as `coin_jax.newton`; q is returned wrapped to [-pi, pi)."""
    axis = lateral_axis() if axis is None else axis
    finite = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) & jnp.all(jnp.isfinite(lam0))
    reachable = target_reachable(chain, target)
    q0s = jnp.where(finite, q0, 0.0)  # keep NaNs out of the (idle) loop
    lam0s = jnp.where(finite, lam0, 0.0)
    st = _State(q0s, lam0s, _residual(chain, target, axis, q0s, lam0s), jnp.asarray(0),
                jnp.asarray(False), finite & reachable)

    def running(s):
        return s.active & (s.res > options.tol) & (s.it < options.max_iter) & ~s.singular \
            & jnp.isfinite(s.res)

    st = jax.lax.while_loop(running, lambda s: _step(chain, target, axis, options, s), st)
    converged = st.res <= options.tol
    scale, _ = moment_scale(chain)
    strict = reduced_hessian_min_eig(chain, st.q, st.lam, target, axis) > 1e-9 * scale
    status = jnp.select(
        [~finite, ~reachable, ~jnp.isfinite(st.res) | ~jnp.all(jnp.isfinite(st.q)), st.singular,
         converged & ~strict, converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)
    return Solution(wrap_angle(st.q), st.lam, tilting_moment(chain, st.q, axis), status, st.it,
                    st.res)


# --------------------------------------------------------------------- multistart (II.E)
MULTISTART_OPTIONS = SolverOptions(tol=1e-10, max_iter=60, max_step=0.5)


def _project(chain, target, q, iterations: int = 25):
    """Damped least-squares IK: pull a random posture towards the target before Newton."""
    def body(_, q):
        _, _, h, jac = lagrangian_derivatives(chain, q, jnp.zeros(3), target)
        dq = jac.T @ jnp.linalg.solve(jac @ jac.T + 1e-3 * jnp.eye(3), h)
        return q + dq * jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.max(jnp.abs(dq)), 1e-300))
    return jax.lax.fori_loop(0, iterations, body, q)


def random_postures(chain: SpatialChain, key, n_seeds: int):
    """Uniform joint angles within the limits (or [-pi, pi] where unbounded), (n_seeds, n)."""
    lo = jnp.where(jnp.isfinite(chain.joint_limits[:, 0]), chain.joint_limits[:, 0], -jnp.pi)
    hi = jnp.where(jnp.isfinite(chain.joint_limits[:, 1]), chain.joint_limits[:, 1], jnp.pi)
    return jax.random.uniform(key, (n_seeds, chain.n), minval=lo, maxval=hi)


def _multistart_one(chain, target, key, n_seeds, options, axis):
    q0 = jax.vmap(_project, (None, None, 0))(chain, target, random_postures(chain, key, n_seeds))
    lam0 = jax.vmap(multiplier_estimate, (None, 0, None))(chain, q0, axis)
    sols = jax.vmap(newton_solve, (None, None, 0, 0, None, None))(chain, target, q0, lam0,
                                                                  options, axis)
    return best_of(sols)


@jax.jit(static_argnames=("n_seeds", "options"))
def _multistart_batch(chain, targets, key, n_seeds, options, axis):
    return jax.vmap(_multistart_one, (None, 0, None, None, None, None))(
        chain, targets, key, n_seeds, options, axis)


def multistart_solve(chain: SpatialChain, targets, n_seeds: int = 128, seed: int = 0,
                     options: SolverOptions = MULTISTART_OPTIONS, chunk: int = 8,
                     axis: TippingAxis | None = None) -> Solution:
    """Global reference for targets (T, 3): random postures, DLS projection, Newton; the
    lowest-eta converged strict minimum wins. Every task uses the same seed stream."""
    targets = _targets(targets)
    axis = lateral_axis() if axis is None else axis
    key = jax.random.PRNGKey(seed)
    n_tasks = len(targets)
    pad = (-n_tasks) % chunk  # whole chunks: one compiled shape serves every call
    padded = jnp.concatenate([targets, jnp.repeat(targets[:1], pad, 0)])
    out = [_multistart_batch(chain, padded[i:i + chunk], key, n_seeds, options, axis)
           for i in range(0, len(padded), chunk)]
    return Solution(*(np.concatenate(xs)[:n_tasks] for xs in zip(*out)))


def _targets(targets):
    targets = jnp.asarray(targets, dtype=jnp.result_type(float))
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets: expected shape (T, 3), got {targets.shape}")
    return targets


# ------------------------------------------------------------ COIN: centre, training, solve
def coin_centre(chain: SpatialChain) -> np.ndarray:
    """Where joint 1's vertical (yaw) axis meets joint 2's horizontal (pitch) axis, at q = 0.

    Raises ValueError for a chain without this pair: the yaw + pitch warm start of Fig 7
    needs both axes through one fixed point (use `multistart_solve` for such chains).
    """
    o = np.asarray(chain.origin_xyz)
    rot, axes = np.asarray(chain.origin_rot), np.asarray(chain.axes)
    yaw = rot[0] @ axes[0]
    pitch = rot[0] @ rot[1] @ axes[1]
    name = chain.joint_names
    tol = GEOMETRY_TOL * max(chain.reach, 1.0)
    if np.linalg.norm(np.cross(yaw, UP)) > GEOMETRY_TOL:
        raise ValueError(f"spatial COIN needs a vertical (y) yaw axis at joint {name[0]!r}, "
                         f"got {yaw.round(6).tolist()}")
    if abs(pitch @ UP) > GEOMETRY_TOL:
        raise ValueError(f"spatial COIN needs a horizontal pitch axis at joint {name[1]!r} "
                         f"after the yaw joint, got {pitch.round(6).tolist()}")
    p1 = o[0] + rot[0] @ o[1]
    offset = np.cross(UP, pitch)
    if abs((p1 - o[0]) @ offset) > tol:
        raise ValueError(f"spatial COIN needs the pitch axis of joint {name[1]!r} to meet the "
                         f"yaw axis of joint {name[0]!r}; they miss by "
                         f"{abs((p1 - o[0]) @ offset):.3g} m")
    return np.array([o[0, 0], p1[1], o[0, 2]])


def rotate_posture(chain: SpatialChain, centre, q, elevation, azimuth):
    """Turn posture q by the pitch joint (joint 2) and then the yaw joint (joint 1) so that its
    tip direction from the centre gets this elevation (beta, from the horizontal) and azimuth
    (gamma = atan2(Pz, Px), Fig 7). Exact when the pitch axis is perpendicular to the tip
    direction, as on the x-axis training postures."""
    tip = forward_kinematics(chain, q) - centre
    t = tip / jnp.linalg.norm(tip)
    axes = joint_axes_world(chain, q)
    pitch_sign = jnp.sign(jnp.cross(axes[1], t)[1])
    d_pitch = elevation - jnp.arctan2(t[1], jnp.hypot(t[0], t[2]))
    t = axis_rotation(axes[1], pitch_sign * d_pitch) @ t
    # a joint turning by +a about +y lowers atan2(z, x) by a
    d_yaw = -(azimuth - jnp.arctan2(t[2], t[0])) * jnp.sign(axes[0][1])
    return q.at[1].add(pitch_sign * d_pitch).at[0].add(d_yaw)


@dataclasses.dataclass(frozen=True)
class SpatialTable:
    """Global optima along the x-axis from the COIN centre and their piecewise fit."""

    chain: SpatialChain
    centre: np.ndarray   # (3,) COIN centre, m
    radii: np.ndarray    # (S,) m
    q: np.ndarray        # (S, n) joint angles, continuous along R
    lam: np.ndarray      # (S, 3)
    eta: np.ndarray      # (S,) kg m
    jumps: np.ndarray    # (S,) bool: sample k starts a new family
    fit: PolyFit         # sigma(R) = [q, lam]
    n_seeds: int


def spatial_train(chain: SpatialChain, radii=None, n_samples: int = 40, n_seeds: int = 128,
                  degree: int = 10, seed: int = 0) -> SpatialTable:
    """Train along the x-axis from the COIN centre (eq 19): multistart at every radius, then
    continuation (each sample warm-started from the previous one) keeps the branch wherever it
    reaches the multistart optimum; jumps split the piecewise fit (DESIGN.md facts 1-2).
    Outermost radii without a strict minimum (beyond the true reach) are dropped; a failure
    inside the range raises ValueError."""
    centre = coin_centre(chain)
    if radii is None:
        reach = float(np.sum(np.linalg.norm(np.asarray(chain.origin_xyz)[2:], axis=-1))
                      + np.linalg.norm(np.asarray(chain.tip_xyz)))
        radii = np.linspace(0.3 * reach, 0.95 * reach, n_samples)
    radii = np.asarray(radii, dtype=float)
    targets = centre + radii[:, None] * np.array([1.0, 0.0, 0.0])
    ref = multistart_solve(chain, targets, n_seeds=n_seeds, seed=seed)
    failed = np.flatnonzero(ref.status != Status.CONVERGED)
    # the reach bound is loose for arms with offsets: drop failing outermost samples
    keep = len(radii) if not failed.size else failed[0]
    if keep < 2 or np.any(ref.status[keep:] == Status.CONVERGED):
        raise ValueError(f"training: multistart found no strict minimum at R = "
                         f"{radii[failed].tolist()} m; raise n_seeds or narrow the radii")
    radii, targets = radii[:keep], targets[:keep]
    ref = Solution(*(x[:keep] for x in ref))
    q, lam, eta = ref.q.copy(), ref.lam.copy(), ref.eta.copy()
    solve = jax.jit(newton_solve, static_argnames="options")
    for k in range(1, len(radii)):
        cont = solve(chain, jnp.asarray(targets[k]), jnp.asarray(q[k - 1]), jnp.asarray(lam[k - 1]),
                     options=MULTISTART_OPTIONS)
        if int(cont.status) == Status.CONVERGED and float(cont.eta) <= eta[k] + SAME_ETA_TOL:
            q[k], lam[k], eta[k] = np.asarray(cont.q), np.asarray(cont.lam), float(cont.eta)
        q[k] = q[k - 1] + np.asarray(wrap_angle(q[k] - q[k - 1]))
    sigma = np.concatenate([q, lam], 1)
    starts = _find_jumps(sigma)
    bounds = [0, *starts, len(radii)]
    fit = _fit_segments(radii, sigma, [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:])],
                        degree)
    jumps = np.zeros(len(radii), bool)
    jumps[starts] = True
    return SpatialTable(chain, centre, radii, q, lam, eta, jumps,
                        PolyFit(*(jnp.asarray(a) for a in fit)), n_seeds)


def warm_starts(chain: SpatialChain, fit: PolyFit, centre, target, axis=None):
    """Fig 7 warm starts for one target (3,): the training posture at R = |P - c| pitched by
    beta and yawed by gamma, and the same posture turned over the top (pitch pi - beta, yaw
    gamma + pi); multipliers by least squares at each. q0 (2, n), lam0 (2, 3)."""
    d = target - centre
    radius = jnp.linalg.norm(d)
    beta = jnp.arctan2(d[1], jnp.hypot(d[0], d[2]))
    gamma = jnp.arctan2(d[2], d[0])
    q_train = evaluate_fit(fit, radius)[:chain.n]
    q0 = jnp.stack([rotate_posture(chain, centre, q_train, beta, gamma),
                    rotate_posture(chain, centre, q_train, jnp.pi - beta, gamma)])
    return q0, jax.vmap(multiplier_estimate, (None, 0, None))(chain, q0, axis)


def _coin_one(chain, fit, centre, target, options, axis):
    q0, lam0 = warm_starts(chain, fit, centre, target, axis)
    return jax.vmap(newton_solve, (None, None, 0, 0, None, None))(chain, target, q0, lam0,
                                                                  options, axis)


@jax.jit(static_argnames=("options",))
def _coin_batch(chain, fit, centre, targets, options, axis):
    sols = jax.vmap(_coin_one, (None, None, None, 0, None, None))(chain, fit, centre, targets,
                                                                  options, axis)
    return best_candidate(sols)


def spatial_coin_solve(table: SpatialTable, targets, options: SolverOptions = SolverOptions(),
                       axis: TippingAxis | None = None) -> Solution:
    """COIN for targets (T, 3) in the base frame, one jitted call: both warm starts of every
    target are solved in one batch and the lowest-eta converged strict minimum wins."""
    axis = lateral_axis() if axis is None else axis
    return _coin_batch(table.chain, table.fit, jnp.asarray(table.centre), _targets(targets),
                       options, axis)


# ------------------------------------------------------------------------------ presets
def turntable_chain(lengths, masses, height: float = 0.3, turntable_mass: float = 2.0,
                    name: str = "turntable") -> SpatialChain:
    """A planar pitch chain (links along x, pitch axes along z) on a yaw turntable whose
    vertical axis meets the first pitch axis at (0, height, 0), the COIN centre."""
    lengths, masses = np.asarray(lengths, float), np.asarray(masses, float)
    k = len(lengths)
    origins = np.concatenate([[[0, 0, 0], [0, height, 0]],
                              np.c_[lengths[:-1], np.zeros((k - 1, 2))]])
    coms = np.concatenate([[[0, 0, 0]], np.c_[lengths / 2, np.zeros((k, 2))]])
    axes = np.array([[0, 1, 0]] + [[0, 0, 1]] * k, float)
    return SpatialChain.create(origins, axes, np.r_[turntable_mass, masses], coms,
                               [lengths[-1], 0, 0], name=name)


def spatial11() -> SpatialChain:
    """The 11-joint arm of Fig 7 (our parameters; the paper gives none): a yaw turntable
    (2 kg, axis through the base origin), a shoulder pitch at 0.3 m height, then 9 joints along
    10 links of 0.35 ... 0.15 m (2.5 m reach), masses 3.0 ... 0.4 kg (18.6 kg with the
    turntable), COMs mid-link. Joints
    4, 7 and 10 bend sideways (axis along the link frame's y), the others pitch (z), so the arm
    can leave the vertical plane of its yaw angle."""
    lengths = np.array([0.35, 0.32, 0.30, 0.28, 0.26, 0.24, 0.22, 0.20, 0.18, 0.15])
    masses = np.array([3.0, 2.7, 2.4, 2.1, 1.8, 1.5, 1.2, 0.9, 0.6, 0.4])
    chain = turntable_chain(lengths, masses, name="spatial11")
    axes = np.asarray(chain.axes).copy()
    axes[[3, 6, 9]] = [0.0, 1.0, 0.0]
    return dataclasses.replace(chain, axes=jnp.asarray(axes))


_SPATIAL_PRESETS = {
    "spatial11": (spatial11, "Fig 7: 11-joint arm, yaw + pitch shoulder, 3 sideways joints, "
                             "2.5 m reach, 18.6 kg"),
    "turntable4": (lambda: turntable_chain([0.6, 0.5, 0.4], [5.0, 3.0, 2.0], name="turntable4"),
                   "yaw turntable under the planar3 arm: 1 yaw + 3 pitch joints"),
}


def spatial_presets() -> dict:
    """Preset name -> SpatialChain."""
    return {name: make() for name, (make, _) in _SPATIAL_PRESETS.items()}


def spatial_preset_descriptions() -> dict:
    return {name: text for name, (_, text) in _SPATIAL_PRESETS.items()}


def chain_from_planar(arm) -> SpatialChain:
    """A `PlanarArm` as a spatial chain in the x-y plane (joint axes z, relative angles):
    spatial q = relative angles theta, planar q = cumsum(theta)."""
    l = np.asarray(arm.link_lengths)
    origins = np.c_[np.r_[0.0, l[:-1]], np.zeros((arm.n, 2))]
    return SpatialChain.create(origins, np.tile([0.0, 0.0, 1.0], (arm.n, 1)),
                               np.asarray(arm.link_masses),
                               np.c_[np.asarray(arm.com_offsets), np.zeros((arm.n, 2))],
                               [l[-1], 0.0, 0.0], name=arm.name)
