"""Newton on the KKT system: convergence, statuses, batching, recompilation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from coin_jax import (PlanarArm, SolverOptions, Status, constraint, feasible_seeds, kkt_residual,
                      multiplier_estimate, multistart_solve, newton_solve, preset)

CONSTRAINT_TOL = 1e-9  # m: the documented bound on |h| for every converged result
solve_batch = jax.jit(jax.vmap(newton_solve, (None, 0, 0, 0, None)), static_argnums=4)


def optimum(arm, target):
    sol = multistart_solve(arm, np.asarray(target)[None], n_seeds=256)
    assert sol.status[0] == Status.CONVERGED
    return jnp.asarray(sol.q[0]), jnp.asarray(sol.lam[0])


def test_quadratic_convergence_near_a_solution():
    arm, target = preset("planar4"), jnp.array([1.1, 0.4])
    q_opt, lam_opt = optimum(arm, target)
    q0, lam0 = q_opt + 0.05 * jnp.array([1.0, -1.0, 0.5, 0.8]), lam_opt
    residuals = [float(newton_solve(arm, target, q0, lam0, SolverOptions(tol=0.0, max_iter=k))
                       .residual) for k in range(6)]
    # once in the quadratic regime r_{k+1} <= C r_k^2 with a modest C, down to round-off
    pairs = [(a, b) for a, b in zip(residuals, residuals[1:]) if 1e-7 < a < 1e-2]
    assert len(pairs) >= 2, residuals
    assert all(b <= 10 * a ** 2 for a, b in pairs), residuals
    assert residuals[-1] < 1e-13


@pytest.mark.slow
def test_vmap_and_jit_equal_unbatched():
    arm = preset("planar4")
    key = jax.random.PRNGKey(0)
    target = jnp.array([0.9, 0.5])
    q0 = feasible_seeds(arm, target, key, 16)
    lam0 = multiplier_estimate(arm, q0)
    targets = jnp.broadcast_to(target, (16, 2))
    batched = solve_batch(arm, targets, q0, lam0, SolverOptions())
    for i in range(16):
        single = newton_solve(arm, target, q0[i], lam0[i])
        assert int(single.status) == int(batched.status[i])
        assert int(single.iterations) == int(batched.iterations[i])
        np.testing.assert_allclose(single.q, batched.q[i], atol=1e-12)


def test_vmap_over_arms_of_the_same_size():
    arms = [preset("planar4"), PlanarArm.create([0.4, 0.6, 0.3, 0.4], [3, 3, 1, 1], name="planar4")]
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *arms)
    target = jnp.array([1.0, 0.3])
    q0 = jnp.array([0.9, 0.2, -0.3, -0.5])
    lam0 = jnp.zeros(2)
    out = jax.vmap(newton_solve, (0, None, None, None))(stacked, target, q0, lam0)
    for i, arm in enumerate(arms):
        single = newton_solve(arm, target, q0, lam0)
        np.testing.assert_allclose(out.q[i], single.q, atol=1e-12)
        assert int(out.status[i]) == int(single.status)


def test_statuses_unreachable_nonfinite_and_not_minimum():
    arm = preset("planar4")  # reach 1.7 m
    q0, lam0 = jnp.zeros(4), jnp.zeros(2)
    assert newton_solve(arm, jnp.array([2.0, 0.0]), q0, lam0).status == Status.UNREACHABLE
    assert newton_solve(arm, jnp.array([jnp.nan, 0.0]), q0, lam0).status == Status.NONFINITE
    assert newton_solve(arm, jnp.array([1.0, 0.0]), jnp.array([0.5, -0.3, 0.2, 0.1]), lam0,
                        SolverOptions(max_iter=1)).status == Status.MAX_ITER
    # a KKT point that maximises eta: minimise -eta (negated masses) and flip the multipliers
    negated = dataclasses.replace(arm, link_masses=-arm.link_masses)
    target = jnp.array([1.0, 0.5])
    q_max, lam_neg = optimum(negated, target)
    sol = newton_solve(arm, target, q_max, -lam_neg)
    assert float(kkt_residual(arm, q_max, -lam_neg, target)) < 1e-9
    assert sol.status == Status.NOT_MINIMUM


def test_second_call_with_new_data_does_not_recompile():
    arm = preset("planar4")
    rng = np.random.default_rng(0)
    make = lambda: (jnp.asarray(rng.uniform(0.3, 1.2, (8, 2))),  # noqa: E731
                    jnp.asarray(rng.normal(size=(8, 4))), jnp.zeros((8, 2)))
    solve_batch(arm, *make(), SolverOptions())
    size = solve_batch._cache_size()
    other = PlanarArm.create([0.4, 0.6, 0.3, 0.4], [3, 3, 1, 1], name="planar4")
    solve_batch(other, *make(), SolverOptions())
    assert solve_batch._cache_size() == size


@settings(max_examples=30, deadline=None)
@given(n=st.integers(3, 5), seed=st.integers(0, 2 ** 31 - 1))
def test_every_converged_result_satisfies_the_constraint(n, seed):
    rng = np.random.default_rng(seed)
    lengths = rng.uniform(0.05, 1.0, n)
    arm = PlanarArm.create(lengths, rng.uniform(0, 10, n), lengths * rng.uniform(0, 1, n))
    r = rng.uniform(arm.inner_reach, arm.reach, 8)
    beta = rng.uniform(-np.pi, np.pi, 8)
    targets = jnp.asarray(np.stack([r * np.cos(beta), r * np.sin(beta)], -1))
    q0 = jnp.asarray(rng.uniform(-np.pi, np.pi, (8, n)))
    sol = solve_batch(arm, targets, q0, multiplier_estimate(arm, q0), SolverOptions())
    ok = np.asarray(sol.status) == Status.CONVERGED
    h = np.abs(np.asarray(constraint(arm, sol.q, targets))).max(-1)
    assert np.all(h[ok] <= CONSTRAINT_TOL)
    assert np.all(np.isfinite(np.asarray(sol.q)[ok]))
    assert set(np.asarray(sol.status).tolist()) <= {int(s) for s in Status}
