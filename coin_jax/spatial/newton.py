"""Newton on the spatial KKT system (eq 7) and the multistart reference (II.E).

The KKT matrix is dense ((n+3) x (n+3)): in relative angles the Hessian is not diagonal, so
the planar O(n) Schur trick (DESIGN.md fact 6) does not apply.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics import wrap_angle
from ..multistart import best_of
from ..newton import Solution, SolverOptions, Status
from .chain import SpatialChain
from .problem import (TippingAxis, lagrangian_derivatives, lateral_axis, moment_scale,
                      multiplier_estimate, reduced_hessian_min_eig, target_reachable,
                      tilting_moment)

INERTIA_SHIFT = 1e-2  # smallest Hessian shift of the inertia correction, times moment_scale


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
