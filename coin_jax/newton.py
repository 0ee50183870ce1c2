"""Newton iterations on the KKT system of eq 7, in one `lax.while_loop` per task.

F(q, lam) = [grad_q L; h] = 0 with Jacobian [[D, J^T], [-J, 0]], D = diag(d2L/dq2), J = dFK/dq.
Because D is diagonal the step needs only a 2x2 Schur complement (DESIGN.md fact 6):
    S dlam = -(h + J D^-1 g),  dq = -D^-1 (g + J^T dlam),  S = J D^-1 J^T.
Every quantity of eq 2-7 depends on q only through the link directions (cos q_i, sin q_i), so
the loop carries those unit vectors instead of q and rotates them by the step with the Cayley
retraction below: no transcendental function inside the loop (DESIGN.md fact 6).
Failures are data (`Status`), never exceptions: the functions are safe under jit and vmap.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .arm import PlanarArm
from .kinematics import wrap_angle
from .moment import moment_coefficients
from .problem import (kkt_inertia_is_correct, lagrangian_derivatives, moment_scale,
                      reduced_hessian_is_pd)


class Status(enum.IntEnum):
    """Per-task outcome of a solve."""

    CONVERGED = 0     # KKT residual below tol at a strict local minimum
    MAX_ITER = 1      # iteration cap reached first
    SINGULAR = 2      # the KKT matrix could not be solved (e.g. arm fully stretched)
    NONFINITE = 3     # NaN/inf in the target or the iterates
    NOT_MINIMUM = 4   # KKT point whose reduced Hessian is not positive definite (saddle, max)
    UNREACHABLE = 5   # target outside the annulus r_min <= |P| <= r_max

    @property
    def label(self) -> str:
        return self.name.lower()


STATUS_LABELS = tuple(s.label for s in Status)


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Newton settings (static: hashable, part of the compiled function's identity).

    tol: scaled KKT residual at which a task has converged (see `problem.kkt_residual`).
    max_iter: iteration cap per task.
    max_step: largest change of any link angle in one step, rad; longer steps are scaled
        down (a plain safeguard: near a solution the full Newton step is always taken).

    inertia_correction: when the KKT matrix has the wrong inertia (the quadratic model is
        not convex on the constraint's tangent space, e.g. near a saddle), step with |D|
        instead of D: a descent step that leads away from saddles and maxima. Near a strict
        minimum the inertia is right and the exact Newton step is taken (DESIGN.md fact 5).
        Plain Newton (False) is the paper's method and converges to any KKT point;
        `coin_solve(method="paper")` uses it.
    """

    tol: float = 1e-10
    max_iter: int = 30
    max_step: float = 0.5
    inertia_correction: bool = True


class Solution(NamedTuple):
    """Result of a solve; every field has the batch shape of the tasks in front."""

    q: jax.Array            # (..., n) absolute link angles, rad
    lam: jax.Array          # (..., m) Lagrange multipliers (m = 2 planar, 3 spatial)
    eta: jax.Array          # (...,) tilting moment at q, kg m
    status: jax.Array       # (...,) int, a `Status`
    iterations: jax.Array   # (...,) Newton iterations taken
    residual: jax.Array     # (...,) scaled KKT residual at q


def target_reachable(arm: PlanarArm, target):
    """|P| inside the arm's closed annulus (with a round-off margin)."""
    lengths = arm.link_lengths
    r = jnp.linalg.norm(target, axis=-1)
    r_max = jnp.sum(lengths, -1)
    r_min = jnp.maximum(0.0, 2 * jnp.max(lengths, -1) - r_max)
    return (r <= r_max * (1 + 1e-12)) & (r >= r_min * (1 - 1e-12))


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
    c, s = jnp.cos(q0), jnp.sin(q0)
    grad, d, h, res = _evaluate(arm, target, c, s, lam0)
    finite = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) & jnp.all(jnp.isfinite(lam0))
    active = target_reachable(arm, target) & finite
    return _State(c, s, lam0, grad, d, h, res, jnp.asarray(0), jnp.asarray(False), active)


def _running(state: _State, options: SolverOptions, cap: int):
    return state.active & (state.res > options.tol) & (state.it < cap) & ~state.singular \
        & jnp.isfinite(state.res)


def _step(arm, target, state: _State, options: SolverOptions) -> _State:
    """One Newton step by the Schur complement, applied by the Cayley retraction."""
    l = arm.link_lengths
    c, s, grad, h = state.c, state.s, state.grad, state.h
    d_floor = 1e-12 * moment_scale(arm)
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


def _finish(arm, target, q0, lam0, state: _State, options: SolverOptions) -> Solution:
    finite_in = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)) \
        & jnp.all(jnp.isfinite(lam0))
    reachable = target_reachable(arm, target)
    q = wrap_angle(jnp.arctan2(state.s, state.c))
    finite_q = jnp.all(jnp.isfinite(state.c)) & jnp.all(jnp.isfinite(state.s))
    converged = state.res <= options.tol
    status = jnp.select(
        [~finite_in, ~reachable, ~jnp.isfinite(state.res) | ~finite_q, state.singular,
         converged & ~reduced_hessian_is_pd(arm, q, state.lam), converged],
        [Status.NONFINITE, Status.UNREACHABLE, Status.NONFINITE, Status.SINGULAR,
         Status.NOT_MINIMUM, Status.CONVERGED], Status.MAX_ITER)
    eta = jnp.sum(moment_coefficients(arm) * state.c)  # eq 6
    return Solution(q, state.lam, eta, status, state.it, state.res)


def newton_solve(arm: PlanarArm, target, q0, lam0, options: SolverOptions = SolverOptions()):
    """Solve one task from the start (q0, lam0). vmap it for batches of tasks or arms;
    for large batches of tasks `newton_solve_batch` avoids waiting on the slowest lane."""
    state = _iterate(arm, target, _init(arm, target, q0, lam0), options, options.max_iter)
    return _finish(arm, target, q0, lam0, state, options)


def _iterate_blocks(arm, targets, state: _State, options: SolverOptions, cap: int,
                    block: int) -> _State:
    """`_iterate` vmapped over blocks of `block` lanes, one block after another: a block's
    intermediates stay in cache (3-5x faster per lane-iteration than one batch-wide vmap on
    this CPU) and each block stops at its own slowest lane, not the batch's."""
    split = lambda x: x.reshape(-1, block, *x.shape[1:])  # noqa: E731
    out = jax.lax.map(
        lambda a: jax.vmap(_iterate, (None, 0, 0, None, None))(arm, a[0], a[1], options, cap),
        (split(targets), jax.tree_util.tree_map(split, state)))
    return jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:]), out)


def newton_solve_batch(arm: PlanarArm, targets, q0, lam0,
                       options: SolverOptions = SolverOptions(), first_pass: int = 8,
                       tail_fraction: float = 0.25, block: int = 1024) -> Solution:
    """`vmap(newton_solve)` over tasks (B, 2), starts (B, n) and (B, 2), one shared arm, with
    the same per-task results, but without running every task to the slowest one.

    Under vmap a while_loop steps every lane until the last one stops (DESIGN.md fact 7), and
    a few tasks that end at `max_iter` would cost every task `max_iter` iterations. So all
    tasks first run at most `first_pass` iterations; the ones still running are then gathered
    into chunks of about tail_fraction * B lanes, finished, and scattered back. Both passes run
    in cache-sized blocks of `block` lanes (`_iterate_blocks`); a batch of at most one block is
    plain `vmap(newton_solve)`.
    """
    batch = targets.shape[0]
    if batch <= block:  # one block: the compaction machinery would cost more than it saves
        return jax.vmap(newton_solve, (None, 0, 0, 0, None))(arm, targets, q0, lam0, options)
    size = -(-batch // block) * block
    if size > batch:  # pad to whole blocks with idle copies of the first task
        targets, q0, lam0 = (
            jnp.concatenate([x, jnp.broadcast_to(x[:1], (size - batch, *x.shape[1:]))])
            for x in (targets, q0, lam0))
    state = jax.vmap(_init, (None, 0, 0, 0))(arm, targets, q0, lam0)
    state = state._replace(active=state.active & (jnp.arange(size) < batch))
    state = _iterate_blocks(arm, targets, state, options, min(first_pass, options.max_iter), block)
    chunk = min(size, max(1, math.ceil(tail_fraction * batch / block)) * block)

    def unfinished(st):
        return jax.vmap(_running, (0, None, None))(st, options, options.max_iter)

    def finish_chunk(st):
        idx = jnp.nonzero(unfinished(st), size=chunk, fill_value=size)[0]
        sub = jax.tree_util.tree_map(lambda x: x.at[idx].get(mode="clip"), st)
        sub = sub._replace(active=sub.active & (idx < size))  # padding lanes stay idle
        sub = _iterate_blocks(arm, targets[jnp.minimum(idx, size - 1)], sub, options,
                              options.max_iter, block)
        return jax.tree_util.tree_map(lambda x, y: x.at[idx].set(y, mode="drop"), st, sub)

    state = jax.lax.while_loop(lambda st: jnp.any(unfinished(st)), finish_chunk, state)
    sol = jax.vmap(_finish, (None, 0, 0, 0, 0, None))(arm, targets, q0, lam0, state, options)
    return jax.tree_util.tree_map(lambda x: x[:batch], sol)
