"""Newton iterations on the KKT system of eq 7, in one `lax.while_loop` per task.

F(q, lam) = [grad_q L; h] = 0 with Jacobian [[D, J^T], [-J, 0]], D = diag(d2L/dq2), J = dFK/dq.
Because D is diagonal the step needs only a 2x2 Schur complement (docs/design.md, fact 6):
    S dlam = -(h + J D^-1 g),  dq = -D^-1 (g + J^T dlam),  S = J D^-1 J^T.
Every quantity of eq 2-7 depends on q only through the link directions (cos q_i, sin q_i), so
the loop carries those unit vectors instead of q and rotates them by the step with the Cayley
retraction below: no transcendental function inside the loop (docs/design.md, fact 6).
Failures are data (`Status`), never exceptions: the functions are safe under jit and vmap.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.batching import Kernel, solve_batch
from ..core.solution import Solution, SolverOptions, all_finite, classify
from .arm import PlanarArm
from .moment import moment_coefficients
from .limits import limited_kernel
from .problem import (CURVATURE_FLOOR, kkt_inertia_is_correct, lagrangian_derivatives,
                      moment_scale, target_reachable)


class _State(NamedTuple):
    """Loop carry of one task: iterate, its KKT pieces (evaluated once per iteration), flags."""

    c: jax.Array         # (n,) cos q
    s: jax.Array         # (n,) sin q
    lam: jax.Array       # (2,)
    grad: jax.Array      # (n,) dL/dq
    d: jax.Array         # (n,) d2L/dq2, the diagonal Hessian
    h: jax.Array         # (2,) constraint residual (eq 3)
    res: jax.Array       # () scaled KKT residual, as `problem.kkt_residual`
    it: jax.Array        # () iterations taken
    singular: jax.Array  # () the last step hit a singular Schur complement
    active: jax.Array    # () solvable task (reachable, finite input)


def _evaluate(arm, target, c, s, lam):
    """grad L, diag Hessian, h (eq 3) and the residual (as `problem.kkt_residual`) from the
    link directions, without sin/cos."""
    l = arm.link_lengths
    grad, d = lagrangian_derivatives(arm, c, s, lam)
    h = target - jnp.stack([jnp.sum(l * c), jnp.sum(l * s)])
    res = jnp.maximum(jnp.max(jnp.abs(grad)) / moment_scale(arm),
                      jnp.max(jnp.abs(h)) / jnp.sum(l))
    return grad, d, h, res


def _init(arm, target, q0, lam0) -> _State:
    return _init_directions(arm, target, jnp.concatenate([jnp.cos(q0), jnp.sin(q0)]), lam0)


def _init_directions(arm, target, cs0, lam0) -> _State:
    """The loop state from a start given as link directions cs0 = [cos q0, sin q0] (2n,)."""
    c, s = cs0[:arm.n], cs0[arm.n:]
    grad, d, h, res = _evaluate(arm, target, c, s, lam0)
    active = target_reachable(arm, target) & all_finite(target, cs0, lam0)
    return _State(c, s, lam0, grad, d, h, res, jnp.asarray(0), jnp.asarray(False), active)


def _running(state: _State, options: SolverOptions, cap: int):
    return state.active & (state.res > options.tol) & (state.it < cap) & ~state.singular \
        & jnp.isfinite(state.res)


def _step(arm, target, state: _State, options: SolverOptions) -> _State:
    """One Newton step by the Schur complement, applied by the Cayley retraction."""
    l = arm.link_lengths
    c, s, grad, h = state.c, state.s, state.grad, state.h
    d_floor = CURVATURE_FLOOR * moment_scale(arm)
    d = jnp.where(jnp.abs(state.d) < d_floor, jnp.where(state.d < 0, -d_floor, d_floor), state.d)
    jx, jy = -l * s, l * c

    def schur(d):
        inv_d = 1.0 / d
        jxd, jyd = jx * inv_d, jy * inv_d
        return inv_d, jxd, jyd, jnp.sum(jx * jxd), jnp.sum(jx * jyd), jnp.sum(jy * jyd)

    parts = schur(d)
    if options.inertia_correction:
        wrong = ~kkt_inertia_is_correct(d, *parts[3:])
        parts = [jnp.where(wrong, b, a) for a, b in zip(parts, schur(jnp.abs(d)))]
    inv_d, jxd, jyd, sxx, sxy, syy = parts
    rx, ry = -(h[0] + jnp.sum(jxd * grad)), -(h[1] + jnp.sum(jyd * grad))
    det = sxx * syy - sxy ** 2
    singular = jnp.abs(det) <= 1e-15 * (jnp.abs(sxx) + jnp.abs(syy)) ** 2
    inv_det = 1.0 / jnp.where(singular, 1.0, det)
    dlam0, dlam1 = (syy * rx - sxy * ry) * inv_det, (sxx * ry - sxy * rx) * inv_det
    dq = -(grad + jx * dlam0 + jy * dlam1) * inv_d
    scale = jnp.minimum(1.0, options.max_step / jnp.maximum(jnp.max(jnp.abs(dq)),
                                                             jnp.finfo(dq.dtype).tiny))
    scale = jnp.where(singular, 0.0, scale)  # keep the last iterate on a singular step
    # Cayley retraction: rotate (c, s) by 2 atan(t) with t = dq/2, i.e. by dq + O(dq^3): a
    # rational unit-norm rotation, so Newton stays quadratic and the loop needs no sin/cos
    t = 0.5 * scale * dq
    t2 = t * t
    k = 1.0 / (1.0 + t2)
    c, s = (c * (1.0 - t2) - 2.0 * t * s) * k, (s * (1.0 - t2) + 2.0 * t * c) * k
    lam = state.lam + scale * jnp.stack([dlam0, dlam1])
    grad, d, h, res = _evaluate(arm, target, c, s, lam)
    return _State(c, s, lam, grad, d, h, res, state.it + 1, singular, state.active)


def _iterate(arm, target, state: _State, options: SolverOptions, cap: int) -> _State:
    return jax.lax.while_loop(lambda st: _running(st, options, cap),
                              lambda st: _step(arm, target, st, options), state)


def _minimum(arm, state: _State):
    """`problem.reduced_hessian_is_pd` at the final iterate, from its carried Hessian
    diagonal (no sin/cos, no re-evaluation)."""
    jx, jy = -arm.link_lengths * state.s, arm.link_lengths * state.c
    inv_d = 1.0 / state.d
    jxd, jyd = jx * inv_d, jy * inv_d
    return kkt_inertia_is_correct(state.d, jnp.sum(jx * jxd), jnp.sum(jx * jyd),
                                  jnp.sum(jy * jyd)) & jnp.all(state.d != 0)


def _finish(arm, target, q0, lam0, state: _State, options: SolverOptions) -> Solution:
    q = jnp.arctan2(state.s, state.c)
    q = jnp.where(q >= jnp.pi, q - 2 * jnp.pi, q)  # wrap_angle's [-pi, pi), without a modulo
    status = classify(all_finite(target, q0, lam0), target_reachable(arm, target),
                      jnp.isfinite(state.res) & jnp.all(jnp.isfinite(state.c))
                      & jnp.all(jnp.isfinite(state.s)), state.singular,
                      state.res <= options.tol,
                      _minimum(arm, state))
    eta = jnp.sum(moment_coefficients(arm) * state.c)  # eq 6
    return Solution(q, state.lam, eta, status, state.it, state.res)


def kernel(arm: PlanarArm, options: SolverOptions = SolverOptions()) -> Kernel:
    """The per-task loop for `core.batching` (arm and options bound): this module's, or the
    interior point of `limits` for an arm with joint limits (`PlanarArm.has_limits`)."""
    if arm.has_limits:
        return limited_kernel(arm, options)
    return Kernel(lambda t, q0, lam0: _init(arm, t, q0, lam0),
                  lambda st, cap: _running(st, options, cap),
                  lambda t, st, cap: _iterate(arm, t, st, options, cap),
                  lambda t, q0, lam0, st: _finish(arm, t, q0, lam0, st, options),
                  options.max_iter)


def direction_kernel(arm: PlanarArm, options: SolverOptions = SolverOptions()) -> Kernel:
    """`kernel` for an arm without limits whose starts are link directions [cos q0, sin q0]
    (2n,) instead of angles: a warm start built as directions (`coin`'s lookup) costs no
    sin/cos. Same iterations and results as `kernel` from q0 = atan2(sin q0, cos q0)."""
    if arm.has_limits:
        raise ValueError("direction_kernel: the arm has joint limits (use `kernel`)")
    return kernel(arm, options)._replace(
        init=lambda t, cs0, lam0: _init_directions(arm, t, cs0, lam0))


def newton_solve(arm: PlanarArm, target, q0, lam0, options: SolverOptions = SolverOptions()):
    """Solve one task from the start (q0, lam0). vmap it for batches of tasks or arms;
    for large batches of tasks `newton_solve_batch` avoids waiting on the slowest lane."""
    return kernel(arm, options).solve(target, q0, lam0)


def newton_solve_batch(arm: PlanarArm, targets, q0, lam0,
                       options: SolverOptions = SolverOptions(), first_pass: int = 8,
                       tail_fraction: float = 0.25, block: int = 1024) -> Solution:
    """`vmap(newton_solve)` over tasks (B, 2), starts (B, n) and (B, 2), one shared arm, with
    the same per-task results, but without running every task to the slowest one
    (`core.batching.solve_batch`: a capped first pass, then only the unfinished lanes)."""
    return solve_batch(kernel(arm, options), targets, q0, lam0, first_pass, tail_fraction, block)
