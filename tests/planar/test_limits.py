"""Planar joint limits: every solver respects `arm.joint_limits` (the interior point of
`planar.limits`), checked against scipy SLSQP; the interior point reduces to plain Newton on an
arm without limits; active-limit reports; COIN within limits."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import (PlanarArm, SolverOptions, Status, absolute_to_relative, active_limits,
                      coin_solve, feasible_seeds, multiplier_estimate,
                      multistart_solve, newton_solve, newton_solve_batch, preset, train,
                      wrap_angle)
from coin_jax.cli.peers import peer_solve
from coin_jax.planar import project_into_limits
from coin_jax.planar.limits import limited_kernel

ETA_TOL = 1e-7          # kg m: limited optimum vs SLSQP's best, and vs the unconstrained solver
FEASIBILITY_TOL = 1e-9  # m for |h|, rad for a joint beyond its limit
N_TASKS = 16
solve_batch = jax.jit(newton_solve_batch, static_argnames="options")


def with_limits(arm, limits):
    return PlanarArm.create(arm.link_lengths, arm.link_masses, arm.com_offsets, limits)


def random_targets(arm, rng, count):
    r = rng.uniform(arm.inner_reach + 0.1, 0.95 * arm.reach, count)
    a = rng.uniform(-np.pi, np.pi, count)
    return np.stack([r * np.cos(a), r * np.sin(a)], 1)


def slsqp_best(arm, target, starts):
    """scipy SLSQP within the limits (`cli.peers`): the lowest eta over the starts among
    feasible successful runs (inf if none)."""
    sol, _ = peer_solve("slsqp", arm, np.asarray(target)[None], np.asarray(starts)[None])
    return float(sol.eta[0]) if sol.status[0] == Status.CONVERGED else np.inf


def task(sol, t):
    """Task t of a batched Solution, as NumPy."""
    return type(sol)(*(np.asarray(x[t]) for x in sol))


def assert_feasible(arm, target, sol, active):
    lim = np.asarray(arm.joint_limits)
    theta = np.asarray(absolute_to_relative(sol.q))
    assert np.all(theta >= lim[:, 0] - FEASIBILITY_TOL)
    assert np.all(theta <= lim[:, 1] + FEASIBILITY_TOL)
    l = np.asarray(arm.link_lengths)
    reach = np.array([l @ np.cos(sol.q), l @ np.sin(sol.q)])
    assert np.max(np.abs(reach - target)) <= FEASIBILITY_TOL
    # an active limit is met with equality; a limit is never active where none is set
    active = np.asarray(active)
    assert not np.any(active & ~np.isfinite(lim))
    np.testing.assert_allclose(np.broadcast_to(theta[:, None], lim.shape)[active], lim[active],
                               atol=1e-8)


def test_interior_point_without_limits_is_plain_newton():
    """The interior point on an arm without a finite limit (masked bounds) takes Newton's steps:
    same statuses and answers as the unconstrained solver from the same starts."""
    arm = preset("planar4")
    rng = np.random.default_rng(0)
    targets = jnp.asarray(random_targets(arm, rng, N_TASKS))
    q0 = jax.vmap(feasible_seeds, (None, 0, None, None))(
        arm, targets, jax.random.PRNGKey(1), 1)[:, 0]
    lam0 = multiplier_estimate(arm, q0)
    options = SolverOptions(max_iter=80)  # the interior point's cap, barrier_max_iter
    free = solve_batch(arm, targets, q0, lam0, options=options)
    limited = jax.jit(jax.vmap(limited_kernel(arm, options).solve))(targets, q0, lam0)
    np.testing.assert_array_equal(limited.status, free.status)
    ok = np.asarray(free.status) == Status.CONVERGED
    assert ok.sum() >= N_TASKS // 2
    np.testing.assert_allclose(limited.eta[ok], free.eta[ok], atol=ETA_TOL)
    np.testing.assert_allclose(wrap_angle(limited.q - free.q)[ok], 0.0, atol=1e-6)
    np.testing.assert_allclose(limited.lam[ok], free.lam[ok], atol=1e-6)
    assert not np.any(active_limits(arm, limited.q))


@pytest.mark.parametrize("arm_seed, n", [(0, 4), (1, 4), (2, 5)])
def test_matches_slsqp_on_random_arms(arm_seed, n):
    rng = np.random.default_rng(10 + arm_seed)
    lengths = rng.uniform(0.2, 0.6, n)
    centre = rng.uniform(-0.5, 0.5, n)
    half = rng.uniform(1.2, 2.6, n)
    limits = np.stack([centre - half, centre + half], 1)
    limits[rng.integers(n)] = [-np.inf, np.inf]  # one joint without limits
    arm = PlanarArm.create(lengths, rng.uniform(0.5, 4.0, n), joint_limits=limits)
    targets = random_targets(arm, rng, 4)
    sol = multistart_solve(arm, targets, n_seeds=64)
    active = np.asarray(active_limits(arm, sol.q))
    finite = np.where(np.isfinite(limits), limits, np.array([-np.pi, np.pi]))
    compared = 0
    for t, target in enumerate(targets):
        # SLSQP from our answer's neighbourhood and from random starts inside the limits
        starts = [sol.q[t] + rng.normal(0, 0.02, n) for _ in range(2)] + \
            [np.cumsum(rng.uniform(finite[:, 0], finite[:, 1])) for _ in range(8)]
        reference = slsqp_best(arm, target, starts)
        if sol.status[t] != Status.CONVERGED:  # only where SLSQP finds no feasible posture either
            assert not np.isfinite(reference), (sol.status[t], reference)
            continue
        assert_feasible(arm, target, task(sol, t), active[t])
        assert np.isfinite(reference)
        assert abs(sol.eta[t] - reference) <= ETA_TOL, (sol.eta[t], reference)
        compared += 1
    assert compared >= 2


def test_limit_that_excludes_the_unconstrained_optimum():
    arm = preset("planar4")
    target = np.array([1.1, 0.4])
    free = multistart_solve(arm, target[None], n_seeds=256)
    theta = np.asarray(absolute_to_relative(free.q[0]))
    j = int(np.argmax(np.abs(theta)))
    limits = np.tile([-3.0, 3.0], (4, 1))
    side = 1 if theta[j] > 0 else 0  # cut the optimum's joint 0.3 rad short of it
    limits[j, side] = theta[j] - np.sign(theta[j]) * 0.3
    limited_arm = with_limits(arm, limits)
    sol = multistart_solve(limited_arm, target[None], n_seeds=64)
    active = np.asarray(active_limits(limited_arm, sol.q))
    assert sol.status[0] == Status.CONVERGED
    assert_feasible(limited_arm, target, task(sol, 0), active[0])
    assert active[0, j, side] and active[0].sum() >= 1
    assert sol.eta[0] >= free.eta[0] - ETA_TOL
    assert sol.eta[0] > free.eta[0] + 1e-3  # the cut costs tilting moment
    starts = [sol.q[0] + 0.02, free.q[0]] + [np.cumsum(np.random.default_rng(3).uniform(
        limits[:, 0], limits[:, 1])) for _ in range(6)]
    assert abs(sol.eta[0] - slsqp_best(limited_arm, target, starts)) <= ETA_TOL
    # the local solve from the unconstrained optimum (projected inside) reaches it too
    q0 = jnp.broadcast_to(project_into_limits(limited_arm, jnp.asarray(free.q[0])), (N_TASKS, 4))
    local = solve_batch(limited_arm, jnp.tile(target, (N_TASKS, 1)), q0,
                        multiplier_estimate(limited_arm, q0))
    assert local.status[0] == Status.CONVERGED
    assert abs(local.eta[0] - sol.eta[0]) <= ETA_TOL
    np.testing.assert_array_equal(active_limits(limited_arm, local.q[0]), active[0])


def test_statuses_and_shapes():
    arm = with_limits(preset("planar4"), np.tile([-2.5, 2.5], (4, 1)))
    targets = np.tile([1.0, 0.2], (N_TASKS, 1))
    targets[1] = [5.0, 0.0]       # beyond reach
    targets[2] = [np.nan, 0.0]
    targets[3] = [1.7, 0.0]       # only the stretched arm reaches it
    q0 = np.tile(np.cumsum([0.6, -0.8, 0.5, -0.4]), (N_TASKS, 1))
    q0[3] = 0.0
    sol = solve_batch(arm, jnp.asarray(targets), jnp.asarray(q0), jnp.zeros((N_TASKS, 2)))
    active = np.asarray(active_limits(arm, sol.q))
    assert active.shape == (N_TASKS, 4, 2) and active.dtype == bool
    assert sol.status[0] == Status.CONVERGED
    assert sol.status[1] == Status.UNREACHABLE
    assert sol.status[2] == Status.NONFINITE
    assert sol.status[3] == Status.SINGULAR
    assert sol.iterations[1] == sol.iterations[2] == 0
    # a task's answer does not depend on its batch; the one-task API under jit and vmap agrees
    alone = jax.jit(newton_solve)(arm, jnp.asarray(targets[0]), jnp.asarray(q0[0]), jnp.zeros(2))
    np.testing.assert_allclose(alone.q, sol.q[0], atol=1e-12)
    assert alone.status == sol.status[0] and alone.iterations == sol.iterations[0]


def test_projection_moves_starts_inside():
    limits = np.array([[-1.0, 1.0], [0.5, 2.0], [-np.inf, np.inf], [-0.2, np.inf]])
    arm = with_limits(preset("planar4"), limits)
    q = jax.random.uniform(jax.random.PRNGKey(0), (64, 4), minval=-10, maxval=10)
    theta = np.asarray(absolute_to_relative(project_into_limits(arm, q)))
    assert np.all(theta > limits[:, 0]) and np.all(theta < limits[:, 1])
    assert np.all(np.abs(theta[:, 2]) <= np.pi)
    inside = jnp.cumsum(jnp.array([0.3, 1.0, 0.1, 0.4]))  # already inside: unchanged
    np.testing.assert_allclose(project_into_limits(arm, inside), inside, atol=1e-12)


@pytest.mark.slow
def test_coin_within_limits_reaches_the_limited_multistart():
    arm = with_limits(preset("planar4"), np.tile([-2.2, 2.2], (4, 1)))
    table = train(arm, n_samples=24, n_seeds=64, n_rays=3)
    targets = random_targets(arm, np.random.default_rng(4), 32)
    sol = coin_solve(table, targets)
    active = np.asarray(active_limits(arm, sol.q))
    reference = multistart_solve(arm, targets, n_seeds=64, seed=1)
    ok = np.asarray(sol.status) == Status.CONVERGED
    for t in np.flatnonzero(ok):
        assert_feasible(arm, targets[t], task(sol, t), active[t])
    found = reference.status == Status.CONVERGED
    reached = ok & (np.asarray(sol.eta) <= reference.eta + ETA_TOL)
    assert reached[found].mean() >= 0.75
    assert np.asarray(active).any()  # these limits bind somewhere in the workspace
