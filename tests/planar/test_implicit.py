"""Implicit-function derivatives of the optimum against central finite differences of
re-solved optima, without and with active joint limits."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import (PlanarArm, SolverOptions, Status, absolute_to_relative, active_limits,
                      coin_solve, lagrangian, multistart_solve, newton_solve, without_limits)
from coin_jax.planar.implicit import (coin_solve_differentiable, implicit_solution,
                                      solve_differentiable)

FD_STEP = 1e-5     # central-difference step (m, kg)
FD_RTOL = 1e-6     # agreement of the derivatives with the finite differences, relative ...
FD_ATOL = 1e-7     # ... and absolute
RESOLVE = SolverOptions(tol=1e-14, max_iter=50)  # the finite differences need tight optima
TARGETS = np.array([[1.0, 0.6], [1.4, -0.2], [0.7, 0.9]])  # generic points, away from jumps


@pytest.fixture(scope="module")
def optima(planar4):
    sol = multistart_solve(planar4, TARGETS, n_seeds=256)
    assert np.all(sol.status == Status.CONVERGED)
    return sol


_newton = jax.jit(newton_solve, static_argnames="options")


def _resolve(arm, target, sol):
    """The optimum for perturbed inputs, from the unperturbed one (same local family)."""
    out = _newton(arm, jnp.asarray(target), sol.q, sol.lam, RESOLVE)
    assert out.status == Status.CONVERGED
    return out


def _close(derivative, fd):
    np.testing.assert_allclose(derivative, fd, rtol=FD_RTOL, atol=FD_ATOL)


def _task(optima, i):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x[i]), optima)


@jax.jit
def _target_derivatives(arm, target, q, lam):
    """Forward-mode d q*/d target, d eta*/d target and reverse-mode d eta*/d target."""
    def q_eta(t):
        sol = solve_differentiable(arm, t, q, lam)
        return sol.q, sol.eta
    return (*jax.jacfwd(q_eta)(target),
            jax.grad(lambda t: solve_differentiable(arm, t, q, lam).eta)(target))


@pytest.mark.parametrize("i", range(len(TARGETS)))
def test_target_derivatives_match_finite_differences(planar4, optima, i):
    sol = _task(optima, i)
    jac_q, jac_eta, grad_eta = _target_derivatives(planar4, jnp.asarray(TARGETS[i]), sol.q,
                                                   sol.lam)
    for k in range(2):
        e = np.eye(2)[k] * FD_STEP
        plus, minus = _resolve(planar4, TARGETS[i] + e, sol), _resolve(planar4, TARGETS[i] - e, sol)
        _close(jac_q[:, k], (plus.q - minus.q) / (2 * FD_STEP))
        _close(jac_eta[k], (plus.eta - minus.eta) / (2 * FD_STEP))
    _close(grad_eta, jac_eta)  # reverse mode (the transposed tangent map) = forward mode
    _close(grad_eta, -sol.lam)  # envelope theorem: d eta*/d P = dL/dP = -lam*


@jax.jit
def _arm_jacobian(arm, targets, optima):
    return jax.jacrev(lambda a: jax.vmap(implicit_solution, (None, 0, 0))(a, targets, optima).eta)(
        arm)


@pytest.mark.parametrize("field", ["link_masses", "link_lengths", "com_offsets"])
def test_arm_derivatives_match_finite_differences(planar4, optima, field):
    # d eta* / d theta for every target and every link: (T, n)
    grads = getattr(_arm_jacobian(planar4, jnp.asarray(TARGETS), optima), field)
    base = getattr(planar4, field)
    for j in range(planar4.n):
        plus = dataclasses.replace(planar4, **{field: base.at[j].add(FD_STEP)})
        minus = dataclasses.replace(planar4, **{field: base.at[j].add(-FD_STEP)})
        for i in range(len(TARGETS)):
            sol = _task(optima, i)
            fd = (_resolve(plus, TARGETS[i], sol).eta - _resolve(minus, TARGETS[i], sol).eta) \
                / (2 * FD_STEP)
            _close(grads[i, j], fd)
    # envelope theorem: d eta*/d theta = dL/d theta at the fixed optimum (q*, lam*)
    envelope = jax.vmap(jax.grad(lagrangian), (None, 0, 0, 0))(
        planar4, jnp.asarray(optima.q), jnp.asarray(optima.lam), jnp.asarray(TARGETS))
    _close(grads, getattr(envelope, field))


def test_coin_solve_differentiable_matches_coin_solve_and_jits(planar4_table):
    targets = jnp.asarray(TARGETS)

    @jax.jit
    def total_eta(t):
        sol = coin_solve_differentiable(planar4_table, t)
        return jnp.sum(sol.eta), sol

    (_, sol), grad = jax.value_and_grad(total_eta, has_aux=True)(targets)
    plain = coin_solve(planar4_table, targets)
    np.testing.assert_array_equal(sol.status, plain.status)
    np.testing.assert_allclose(sol.eta, plain.eta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.q, plain.q, rtol=0, atol=1e-12)
    _close(grad, -sol.lam)  # per target, d eta*/d P = -lam* (envelope theorem)


# ----------------------------------------------------------------------------- joint limits
LIMITED = SolverOptions(tol=1e-13)  # tight limited optima for the finite differences
LIMIT_OFFSET = (0.2, 1.0)  # rad: joint 2's limits, above its unconstrained optimal angle
WRONG_BY = 1e-2  # the unaugmented IFT misses the finite differences by more than this

_limited_solve = jax.jit(newton_solve, static_argnames="options")


def _resolve_limited(arm, target, sol):
    out = _limited_solve(arm, jnp.asarray(target), sol.q, sol.lam, LIMITED)
    assert out.status == Status.CONVERGED
    return out


@pytest.fixture(scope="module")
def limited(planar4, optima):
    """(arm, target, optimum, active): planar4 with joint 2 limited to theta_2* + LIMIT_OFFSET,
    which the unconstrained optimum theta* for TARGETS[0] violates; the limited optimum sits
    on the lower limit of joint 2, the only active one."""
    sol = _task(optima, 0)
    limits = np.array([[-np.inf, np.inf]] * planar4.n)
    limits[1] = absolute_to_relative(sol.q)[1] + np.array(LIMIT_OFFSET)
    arm = PlanarArm.create(planar4.link_lengths, planar4.link_masses, planar4.com_offsets, limits)
    out = _limited_solve(arm, jnp.asarray(TARGETS[0]), sol.q, sol.lam, LIMITED)
    assert out.status == Status.CONVERGED
    active = np.asarray(active_limits(arm, out.q))
    expected = np.zeros((planar4.n, 2), bool)
    expected[1, 0] = True  # joint 2's lower limit, and only it
    np.testing.assert_array_equal(active, expected)
    return arm, TARGETS[0], out, active


@jax.jit
def _limited_target_derivatives(arm, target, sol, active):
    """d q*/d target and d eta*/d target, forward mode, with the active limits (`active`)
    and without them (the unaugmented formula of an arm without limits)."""
    def q_eta(t, a, act):
        out = implicit_solution(a, t, sol, act)
        return out.q, out.eta
    return jax.jacfwd(q_eta)(target, arm, active), jax.jacfwd(q_eta)(target, without_limits(arm), None)


def test_limited_target_derivatives_match_finite_differences(limited):
    arm, target, sol, active = limited
    (jac_q, jac_eta), (old_q, old_eta) = _limited_target_derivatives(arm, jnp.asarray(target),
                                                                     sol, active)
    for k in range(2):
        e = np.eye(2)[k] * FD_STEP
        plus, minus = _resolve_limited(arm, target + e, sol), _resolve_limited(arm, target - e, sol)
        fd_q, fd_eta = (plus.q - minus.q) / (2 * FD_STEP), (plus.eta - minus.eta) / (2 * FD_STEP)
        _close(jac_q[:, k], fd_q)
        _close(jac_eta[k], fd_eta)
        # the active joint stays on its limit
        _close(absolute_to_relative(jac_q[:, k])[1], 0.0)
        assert np.max(np.abs(old_q[:, k] - fd_q)) > WRONG_BY
        assert abs(old_eta[k] - fd_eta) > WRONG_BY
    # reverse mode through solve_differentiable = forward mode; envelope theorem
    grad_eta = jax.jit(jax.grad(lambda t: solve_differentiable(
        arm, t, sol.q, sol.lam, LIMITED).eta))(jnp.asarray(target))
    _close(grad_eta, jac_eta)
    _close(grad_eta, -sol.lam)


@jax.jit
def _limited_arm_gradient(arm, target, sol, active):
    return jax.grad(lambda a: implicit_solution(a, target, sol, active).eta)(arm)


@pytest.mark.parametrize("field", ["link_masses", "link_lengths", "joint_limits"])
def test_limited_arm_derivatives_match_finite_differences(limited, field):
    arm, target, sol, active = limited
    grads = getattr(_limited_arm_gradient(arm, target, sol, active), field)
    old = getattr(_limited_arm_gradient(without_limits(arm), target, sol, None), field)
    base = getattr(arm, field)
    entries = [(1, 0)] if field == "joint_limits" else [(j,) for j in range(arm.n)]  # finite
    fds = []
    for idx in entries:
        plus = dataclasses.replace(arm, **{field: base.at[idx].add(FD_STEP)})
        minus = dataclasses.replace(arm, **{field: base.at[idx].add(-FD_STEP)})
        fds.append((_resolve_limited(plus, target, sol).eta
                    - _resolve_limited(minus, target, sol).eta) / (2 * FD_STEP))
    rows = tuple(np.array(entries).T)
    _close(grads[rows], fds)
    assert np.max(np.abs(old[rows] - np.array(fds))) > WRONG_BY
    if field == "joint_limits":
        assert grads[1, 0] > 0  # d eta*/d lo_2 = its multiplier nu > 0 (strictly active)
    else:  # envelope theorem: nu^T c does not depend on masses or lengths
        _close(grads, getattr(jax.grad(lagrangian)(arm, sol.q, sol.lam, jnp.asarray(target)),
                              field))
