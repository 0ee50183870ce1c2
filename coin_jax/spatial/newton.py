"""Newton on the spatial KKT system (eq 7) within the joint limits, and the multistart
reference (II.E).

The KKT matrix is dense ((n+3) x (n+3)): in relative angles the Hessian is not diagonal, so
the planar O(n) Schur trick (DESIGN.md fact 6) does not apply.

Joint limits (issue 8): eq 3 with lo_i <= q_i <= hi_i wherever `chain.joint_limits` is finite.
Spatial q are the joint angles themselves, so the slacks are c = [q - lo; hi - q] >= 0
(G = [I; -I], where limits.py's planar G = [D; -D] acts on absolute angles). The method is limits.py's primal-dual interior point, in the same while_loop as
the unlimited solve: the log barrier -mu sum log c_j is added to L of eq 7, and Newton on the
perturbed KKT conditions
    grad L - G^T z = 0,   h = 0,   z_j c_j = mu
eliminates the bound multipliers z. What is left is the dense system of eq 7 with a diagonal
added to the Hessian:
    [[H + diag(z/c), J^T], [J, 0]] [dq; dlam] = [-(grad L - G^T mu/c); h],
with the same inertia correction (DESIGN.md fact 5) and step cap. As in limits.py, mu falls
superlinearly each time the barrier subproblem is solved to 10 mu, the fraction-to-boundary
rule (tau = max(0.99, 1 - mu)) keeps c > 0 and z > 0, and z c stays within a factor 1e10 of mu.
A warm start outside the limits (a rotated training posture may be) is first moved strictly
inside, at least min(margin, (hi - lo) / 4) rad (`limits.project_into_limits`); joints without
limits keep their start. Unset bounds are masked: their slack is 1 and their z, barrier terms
and step bound are exactly 0 (or 1), so on a chain without a finite limit every iterate is the
unlimited Newton iterate, bit for bit.

Status as `coin_jax.newton.Status`. CONVERGED: stationarity, h and complementarity
(max z_j c_j / moment_scale) below tol, and the reduced Hessian of the barrier-free problem on
the null space of J and of the active limits' rows positive definite (limits.py's
second-order test). A start from which the limits block the target ends as max_iter.
`active_limits` reports which limits a solution meets. Joints without limits are returned
wrapped to [-pi, pi); limited joints as solved, within their limits (hi may exceed pi: the
Panda's joint 6).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.angles import wrap_angle
from ..core.batching import chunked
from ..core.interior import (ACTIVE_TOL, active_in_limits, boundary_tau, clip_multipliers,
                             fraction_to_boundary, free_joints, into_box, next_barrier,
                             uniform_in_limits)
from ..core.selection import best_of
from ..core.solution import MULTISTART_OPTIONS, Solution, SolverOptions, Status
from .chain import SpatialChain
from .problem import (TippingAxis, lagrangian_derivatives, lateral_axis, moment_scale,
                      multiplier_estimate, target_reachable, tilting_moment)

INERTIA_SHIFT = 1e-2  # smallest Hessian shift of the inertia correction, times moment_scale
STRICT_MIN = 1e-9     # smallest reduced-Hessian eigenvalue of a strict minimum, x moment_scale
MARGIN = SolverOptions.margin  # starts move at least min(MARGIN, (hi - lo) / 4) inside, rad
MU0 = SolverOptions.mu0        # initial barrier parameter, relative to moment_scale


class _State(NamedTuple):
    q: jax.Array         # (n,) joint angles, strictly inside the limits
    lam: jax.Array       # (3,) multipliers of h
    z: jax.Array         # (2n,) multipliers of c >= 0 ([lower; upper]; 0 where unset)
    mu_rel: jax.Array    # () barrier parameter / moment_scale
    res: jax.Array       # () scaled KKT error of the limited problem (`_errors` at mu = 0)
    it: jax.Array        # () iterations taken
    singular: jax.Array  # () the last step met a singular KKT matrix
    active: jax.Array    # () solvable task (finite input, reachable target)


# ----------------------------------------------------------------------------- limits
def _bounds(chain):
    """b (2n,) and the finite mask (2n,) of the slacks c = [q; -q] - b = [q - lo; hi - q]."""
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    mask = jnp.concatenate([jnp.isfinite(lo), jnp.isfinite(hi)])
    return jnp.where(mask, jnp.concatenate([lo, -hi]), 0.0), mask


def _slack(q, b, mask):
    """c (2n,); 1 where a bound is unset, so that masked terms stay finite."""
    return jnp.where(mask, jnp.concatenate([q, -q]) - b, 1.0)


def _bound_force(v):
    """G^T v for G = [I; -I]: lower minus upper entries, (n,)."""
    n = v.shape[0] // 2
    return v[:n] - v[n:]


def _into_limits(chain, q):
    """q (n,) with every limited joint strictly inside its limits (`core.interior.into_box`)
    and the others unchanged."""
    lo, hi = chain.joint_limits[:, 0], chain.joint_limits[:, 1]
    return jnp.where(free_joints(chain.joint_limits), q, into_box(q, lo, hi, MARGIN))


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


# ----------------------------------------------------------------------------- the loop
def _errors(chain, grad, h, z, slack, mask, mu):
    """Scaled KKT error of the barrier problem at mu; at mu = 0 of the limited problem, which
    without a finite limit is the residual of eq 7 (max |grad L| / moment_scale, |h| / reach)."""
    scale, reach = moment_scale(chain)
    base = jnp.maximum(jnp.max(jnp.abs(grad - _bound_force(z))) / scale,
                       jnp.max(jnp.abs(h)) / reach)
    return jnp.maximum(base, jnp.max(jnp.where(mask, jnp.abs(z * slack - mu), 0.0)) / scale)


def _step(chain, target, axis, options, bounds, st: _State) -> _State:
    """Dense primal-dual step on [[W, J^T], [J, 0]] [dq; dlam] = [-grad L_mu; h] (eq 7),
    W = H + diag(z/c), grad L_mu = grad L - G^T mu/c (module docstring).

    Inertia correction (DESIGN.md fact 5): where the reduced Hessian Z^T W Z has an
    eigenvalue <= 0, W is shifted by s I (shifting Z^T W Z by s, Z orthonormal) so
    that the tangential step descends; at a strict minimum s = 0 and the step is plain
    Newton (quadratic convergence). Without it Newton from random 11-joint postures ends on
    saddles almost every time."""
    n = chain.n
    b, mask = bounds
    scale_m, _ = moment_scale(chain)
    grad, hess, h, jac = lagrangian_derivatives(chain, st.q, st.lam, target, axis)
    slack = _slack(st.q, b, mask)
    # barrier update (Fiacco-McCormick, as limits.py): the subproblem at mu is solved to 10 mu
    mu_rel = next_barrier(st.mu_rel, _errors(chain, grad, h, st.z, slack, mask,
                                             st.mu_rel * scale_m), options.tol)
    mu = mu_rel * scale_m
    sigma = jnp.where(mask, st.z / slack, 0.0)
    hess = hess + jnp.diag(sigma[:n] + sigma[n:])  # G^T diag(z/c) G
    grad = grad - _bound_force(jnp.where(mask, mu / slack, 0.0))
    _, sv, vt = jnp.linalg.svd(jac, full_matrices=True)
    z_basis = vt[3:].T
    lam_min = jnp.linalg.eigvalsh(z_basis.T @ hess @ z_basis)[0]
    shift = jnp.where(lam_min > 0, 0.0, INERTIA_SHIFT * scale_m - 2.0 * lam_min)
    hess = hess + shift * jnp.eye(n)
    kkt = jnp.block([[hess, jac.T], [jac, jnp.zeros((3, 3))]])
    rhs = jnp.concatenate([-grad, h])
    x = jnp.linalg.solve(kkt, rhs)
    bad_solve = jnp.linalg.norm(kkt @ x - rhs) > 1e-8 * (
        jnp.linalg.norm(kkt) * jnp.linalg.norm(x) + jnp.linalg.norm(rhs))
    singular = (sv[-1] <= 1e-10 * sv[0]) | ~jnp.all(jnp.isfinite(x)) | bad_solve
    x = jnp.where(singular, 0.0, x)  # keep the last iterate on a singular step
    dq, dlam = x[:n], x[n:]
    g_dq = jnp.where(mask, jnp.concatenate([dq, -dq]), 0.0)
    dz = jnp.where(mask, mu / slack - st.z - sigma * g_dq, 0.0)
    tau = boundary_tau(mu_rel)
    alpha = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                          jnp.finfo(dq.dtype).tiny))
    alpha = jnp.minimum(alpha, fraction_to_boundary(slack, g_dq, tau))
    alpha_z = fraction_to_boundary(jnp.where(mask, st.z, 1.0), dz, tau)
    q, lam = st.q + alpha * dq, st.lam + alpha * dlam
    slack = _slack(q, b, mask)
    z = clip_multipliers(st.z + alpha_z * dz, mu, slack, mask)
    grad, _, h, _ = lagrangian_derivatives(chain, q, lam, target, axis)
    return _State(q, lam, z, mu_rel, _errors(chain, grad, h, z, slack, mask, 0.0), st.it + 1,
                  singular, st.active)


def _init(chain, target, q0, lam0, axis, bounds, finite) -> _State:
    q = _into_limits(chain, jnp.where(finite, q0, 0.0))  # keep NaNs out of the (idle) loop
    lam = jnp.where(finite, lam0, 0.0)
    b, mask = bounds
    slack = _slack(q, b, mask)
    mu_rel = jnp.asarray(MU0, q.dtype)
    z = jnp.where(mask, mu_rel * moment_scale(chain)[0] / slack, 0.0)  # on the central path
    grad, _, h, _ = lagrangian_derivatives(chain, q, lam, target, axis)
    return _State(q, lam, z, mu_rel, _errors(chain, grad, h, z, slack, mask, 0.0),
                  jnp.asarray(0), jnp.asarray(False), finite & target_reachable(chain, target))


def _reduced_min_eig(hess, jac, active, scale):
    """Smallest eigenvalue of Z^T H Z, Z spanning the null space of J and of the active limits'
    rows e_j (the second-order test of the limited problem, as limits.py's).

    That space is the null space of J with its active columns zeroed, less the e_j: with H's
    active rows and columns replaced by those of scale I the reduced matrix there is block
    diagonal, with Z^T H Z's eigenvalues and scale. Same size as the unlimited test (a 3 x n
    SVD), and with no active limit the same numbers as `problem.reduced_hessian_min_eig`.
    Assumes the free joints' columns of J have rank 3 (independent active constraints)."""
    jac = jnp.where(active, 0.0, jac)
    hess = jnp.where(active[:, None] | active[None, :], jnp.diag(jnp.where(active, scale, 0.0)),
                     hess)
    z = jnp.linalg.svd(jac, full_matrices=True)[2][3:].T
    return jnp.linalg.eigvalsh(z.T @ hess @ z)[0]


def newton_solve(chain: SpatialChain, target, q0, lam0, options: SolverOptions = SolverOptions(),
                 axis: TippingAxis | None = None) -> Solution:
    """One task (target (3,), start q0 (n,), lam0 (3,)) in one lax.while_loop; vmappable.

    Within `chain.joint_limits` (module docstring; `without_limits` drops them): q0 is first
    moved strictly inside. Status semantics as `core.solution.Status`; q is returned with its
    unlimited joints wrapped to [-pi, pi) and its limited ones within [lo, hi]."""
    axis = lateral_axis() if axis is None else axis
    finite = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) & jnp.all(jnp.isfinite(lam0))
    bounds = _bounds(chain)
    st = _init(chain, target, q0, lam0, axis, bounds, finite)

    def running(s):
        return s.active & (s.res > options.tol) & (s.it < options.max_iter) & ~s.singular \
            & jnp.isfinite(s.res)

    st = jax.lax.while_loop(running, lambda s: _step(chain, target, axis, options, bounds, s), st)
    converged = st.res <= options.tol
    scale, _ = moment_scale(chain)
    b, mask = bounds
    _, hess, _, jac = lagrangian_derivatives(chain, st.q, st.lam, target, axis)
    limit_active = mask & (st.z / scale > _slack(st.q, b, mask))  # as limits.py
    strict = _reduced_min_eig(hess, jac, limit_active[:chain.n] | limit_active[chain.n:],
                              scale) > STRICT_MIN * scale
    status = jnp.select(
        [~finite, ~target_reachable(chain, target),
         ~jnp.isfinite(st.res) | ~jnp.all(jnp.isfinite(st.q)), st.singular,
         converged & ~strict, converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)
    q = jnp.where(free_joints(chain.joint_limits), wrap_angle(st.q), st.q)
    return Solution(q, st.lam, tilting_moment(chain, st.q, axis), status, st.it, st.res)


# --------------------------------------------------------------------- multistart (II.E)


def _project(chain, target, q, iterations: int = 25):
    """Damped least-squares IK: pull a random posture towards the target before Newton,
    each step clipped to the limits moved inside (`_inner_box`), so the seed stays inside."""
    lo, hi = _inner_box(chain)

    def body(_, q):
        _, _, h, jac = lagrangian_derivatives(chain, q, jnp.zeros(3), target)
        dq = jac.T @ jnp.linalg.solve(jac @ jac.T + 1e-3 * jnp.eye(3), h)
        return jnp.clip(q + dq * jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                                 jnp.finfo(dq.dtype).tiny)),
                        lo, hi)
    return jax.lax.fori_loop(0, iterations, body, q)


def random_postures(chain: SpatialChain, key, n_seeds: int):
    """Uniform joint angles over the limits, (n_seeds, n): over [lo, hi] (at most a 2 pi
    window from lo), from lo or up to hi over 2 pi where one side is unset, and over
    [-pi, pi] where both are."""
    return uniform_in_limits(key, chain.joint_limits, n_seeds)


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


def multistart_solve(chain: SpatialChain, targets, *, n_seeds: int = 128, seed: int = 0,
                     options: SolverOptions = MULTISTART_OPTIONS, chunk: int = 8,
                     progress: bool = False, axis: TippingAxis | None = None) -> Solution:
    """Global reference for targets (T, 3), in chunks of `chunk` tasks (NumPy): random
    postures, DLS projection, Newton; the lowest-eta converged minimum wins, within the joint
    limits (seeds, projection and Newton stay inside them). Every task uses the same seed
    stream, so a task's result does not depend on its batch."""
    targets = check_targets(targets)
    if n_seeds < 1:
        raise ValueError(f"n_seeds: need at least 1, got {n_seeds}")
    axis = lateral_axis() if axis is None else axis
    key = jax.random.PRNGKey(seed)
    return chunked(lambda t: _multistart_batch(chain, t, key, n_seeds, options, axis), targets,
                   chunk, progress)


def check_targets(targets):
    targets = jnp.asarray(targets, dtype=jnp.result_type(float))
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets: expected shape (T, 3), got {targets.shape}")
    return targets
