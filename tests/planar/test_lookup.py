"""The default method's lookup warm start, its candidate passes and the batch driver, against
the previous default (the 4 rays nearest to beta, rotated polynomial fits) and plain vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import (PlanarArm, SolverOptions, Status, coin_solve, candidate_starts,
                      multistart_solve, preset, reaches_reference, train, warm_starts)
from coin_jax.planar import coin, moment_scale, random_targets
from coin_jax.planar.multistart import solve_candidates
from coin_jax.core.batching import map_chunks, solve_batch
from coin_jax.planar.newton import direction_kernel, kernel
from coin_jax.planar.training import exchange_neighbours, lookup_arrays

TASKS = 512  # one compiled shape for every comparison here


def ray_fits_solve(table, targets, n_candidates=4):
    """The previous default method on the same table: the n_candidates rays nearest to beta."""
    q0, lam0 = warm_starts(table.arm, table.device["fits"], table.device["directions"],
                           jnp.asarray(targets), n_candidates)
    return jax.jit(solve_candidates, static_argnums=4)(table.arm, jnp.asarray(targets), q0, lam0,
                                                      SolverOptions())


def same_answers(new, old, arm, tol=SolverOptions().tol):
    """Same statuses, and eta within twice the solver's tolerance (the residual tol bounds
    each answer's own eta error by about tol x moment_scale)."""
    np.testing.assert_array_equal(np.asarray(new.status), np.asarray(old.status))
    both = np.asarray(new.status) == Status.CONVERGED
    gap = np.abs(np.asarray(new.eta) - np.asarray(old.eta))[both]
    assert gap.max() <= 2 * tol * float(moment_scale(arm)), gap.max()


def test_lookup_answers_equal_the_ray_fits_method(planar4_table):
    targets = random_targets(planar4_table.arm, TASKS, seed=9)
    new = coin_solve(planar4_table, targets)
    same_answers(new, ray_fits_solve(planar4_table, targets), planar4_table.arm)
    assert np.all(np.asarray(new.status) == Status.CONVERGED)


@pytest.mark.slow
@pytest.mark.parametrize("arm_seed", [0, 1, 2])
def test_lookup_answers_equal_the_ray_fits_method_on_random_arms(arm_seed):
    """Measured 2026-12-16: same statuses on every task, |eta gap| <= 1.06 tol x scale."""
    rng = np.random.default_rng(100 + arm_seed)
    n = int(rng.integers(3, 7))
    lengths = rng.uniform(0.2, 0.8, n)
    arm = PlanarArm.create(lengths, rng.uniform(0.5, 5.0, n), lengths * rng.uniform(0.2, 0.8, n))
    table = train(arm, n_samples=64, n_seeds=128)
    targets = random_targets(arm, TASKS, seed=arm_seed)
    same_answers(coin_solve(table, targets), ray_fits_solve(table, targets), arm)


def test_cells_are_mostly_one_family_and_one_start(planar4_table):
    lookup = lookup_arrays(planar4_table)
    family = lookup["family"]  # a corner's family is labelled by its first corner
    assert np.all(family[..., 0] == 0)
    for c in range(1, 4):
        assert np.all(family[..., c] <= c)
        # ... and that corner is its own family's label
        label = family[..., c:c + 1]
        assert np.all(np.take_along_axis(family, label, -1) == label)
    one = lookup["cells"][..., -4] > 0.5
    np.testing.assert_array_equal(one, np.all(family == 0, -1))
    np.testing.assert_array_equal(lookup["cells"][..., -3:], family[..., 1:])
    assert planar4_table.device["mixed_share"] < 0.05
    targets = random_targets(planar4_table.arm, TASKS, seed=9)
    _, _, used = candidate_starts(planar4_table, targets, with_used=True)
    assert np.mean(np.asarray(used).sum(1)) < 1.1


def test_corners_start_nearest_first_and_the_other_ray_second():
    """Corner 2 r + i lies on ray k + r, radius j + i; a target near ray k + 1 and radius j
    tries (k+1, j), then (k, j) on the other ray, then (k+1, j+1), then (k, j+1)."""
    w, f = jnp.array([0.8, 0.2, 0.4, 0.6]), jnp.array([0.3, 0.3, 0.9, 0.6])
    np.testing.assert_array_equal(coin.corner_order(w, f), [[2, 0, 3, 1], [0, 2, 1, 3],
                                                            [1, 3, 0, 2], [3, 1, 2, 0]])


def test_mirror_image_targets_get_mirror_answers(planar4_table):
    targets = random_targets(planar4_table.arm, TASKS, seed=9)
    targets[:, 1] = np.abs(targets[:, 1])
    mirrored = targets * np.array([1.0, -1.0])
    up, down = coin_solve(planar4_table, targets), coin_solve(planar4_table, mirrored)
    np.testing.assert_array_equal(up.status, down.status)
    np.testing.assert_allclose(up.eta, down.eta, atol=2e-9)


@pytest.mark.parametrize("idle", [False, True])
def test_solve_batch_equals_plain_vmap(planar4, idle):
    """More lanes than one block: the sweeps (the active lanes in order, then the stragglers
    compacted) give every lane exactly the iterations and answer of its own unbatched solve,
    also with idle lanes (non-finite targets, every third lane) among them."""
    k = direction_kernel(planar4, SolverOptions())
    targets = jnp.asarray(random_targets(planar4, 2500, seed=3))
    if idle:
        targets = targets.at[::3].set(jnp.nan)
    q0 = jax.random.uniform(jax.random.PRNGKey(0), (2500, 4), minval=-np.pi, maxval=np.pi)
    cs0 = jnp.concatenate([jnp.cos(q0), jnp.sin(q0)], 1)
    lam0 = jnp.zeros((2500, 2))
    plain = jax.jit(jax.vmap(k.solve))(targets, cs0, lam0)
    assert np.asarray(plain.iterations).max() > 2  # stragglers were compacted
    for tail_step in (None, 3):  # to max_iter, or in rounds of 3 iterations
        swept = jax.jit(lambda t, a, b, ts=tail_step: solve_batch(k, t, a, b, 2, 0.25, 512, ts))(
            targets, cs0, lam0)
        np.testing.assert_array_equal(swept.status, plain.status)
        np.testing.assert_array_equal(swept.iterations, plain.iterations)
        np.testing.assert_allclose(swept.q, plain.q, atol=1e-12)
    assert np.all((np.asarray(plain.status)[::3] == Status.NONFINITE) == idle)


def test_direction_starts_equal_angle_starts(planar4):
    targets = jnp.asarray(random_targets(planar4, 64, seed=5))
    q0 = jax.random.uniform(jax.random.PRNGKey(1), (64, 4), minval=-np.pi, maxval=np.pi)
    lam0 = jnp.zeros((64, 2))
    by_angle = jax.vmap(kernel(planar4).solve)(targets, q0, lam0)
    by_direction = jax.vmap(direction_kernel(planar4).solve)(
        targets, jnp.concatenate([jnp.cos(q0), jnp.sin(q0)], 1), lam0)
    np.testing.assert_array_equal(by_angle.status, by_direction.status)
    np.testing.assert_allclose(by_angle.q, by_direction.q, atol=1e-12)
    with pytest.raises(ValueError, match="joint limits"):
        direction_kernel(PlanarArm.create([1, 1, 1], [1, 1, 1], joint_limits=[[-1, 1]] * 3))


def test_more_mixed_tasks_than_one_pass_holds(planar4_table):
    """Targets in mixed cells only, with room for a few of them per pass: the extra passes
    give the answers of one pass that holds them all."""
    lookup = lookup_arrays(planar4_table)
    k, j = np.nonzero(np.any(lookup["family"] != 0, -1))
    assert k.size
    grid = lookup["grid"]
    radius = grid[0] + (j + 0.5) * grid[1]
    beta = (k + 0.5) * grid[2]
    targets = np.stack([radius * np.cos(beta), radius * np.sin(beta)], 1)[:64]
    arm = planar4_table.arm
    rays = coin.ray_arrays(planar4_table)
    solve = lambda t, cs, lam: jax.vmap(direction_kernel(arm).solve)(t, cs, lam)  # noqa: E731

    def best(capacity):
        starts = coin._lookup(arm, rays, jnp.asarray(targets), 4)
        return coin.best_over_candidates(solve, jnp.asarray(targets), starts, capacity)
    one_pass, passes = jax.jit(lambda: best(None))(), jax.jit(lambda: best(4))()
    np.testing.assert_array_equal(one_pass.status, passes.status)
    np.testing.assert_allclose(one_pass.eta, passes.eta, atol=1e-12)


@pytest.mark.slow  # 12-14 s on the AMD VM, mostly compiling a second program: a variant
def test_chunks_equal_one_piece(planar4_table):
    """A batch solved in chunks (`map_chunks`, as coin_batch does beyond CHUNK tasks; here 3
    chunks of 834, the last one padded) gets the answers of the same batch in one piece."""
    t = planar4_table
    targets = jnp.asarray(random_targets(t.arm, 2500, seed=12))
    rays, share = coin.ray_arrays(t), coin.secondary_share(t)
    solve = lambda x: coin.coin_batch(t.arm, rays, x, 4, SolverOptions(), share)  # noqa: E731
    chunks, whole = jax.jit(lambda x: map_chunks(solve, (x,), 1024))(targets), solve(targets)
    for field in ("status", "iterations"):
        np.testing.assert_array_equal(getattr(chunks, field), getattr(whole, field))
    np.testing.assert_allclose(chunks.q, whole.q, atol=1e-12)


def test_exchange_restores_a_sample_the_multistart_missed(planar4_table):
    t = planar4_table
    d, s = 3, 40
    targets = t.radii[None, :, None] * np.stack([np.cos(t.directions), np.sin(t.directions)],
                                                -1)[:, None]
    q, lam, eta = t.q.copy(), t.lam.copy(), t.eta.copy()
    q[d, s], lam[d, s], eta[d, s] = np.nan, np.nan, np.nan  # a sample with no minimum found
    q[d, s + 5] = -q[d, s + 5]  # and one at another local minimum (or a saddle): worse eta
    eta[d, s + 5] = eta[d, s + 5] + 1.0
    q2, _, eta2 = exchange_neighbours(t.arm, targets, t.directions, q, lam, eta)
    np.testing.assert_allclose(eta2[d, [s, s + 5]], t.eta[d, [s, s + 5]], atol=1e-8)
    assert np.all(np.isfinite(q2))


def test_extra_samples_join_the_starts_nearby(planar4_table):
    targets = random_targets(planar4_table.arm, 8, seed=11)
    sol = coin_solve(planar4_table, targets)
    updated = planar4_table.with_extra_samples(targets[:2], sol.q[:2], sol.lam[:2])
    _, _, used = candidate_starts(updated, targets, with_used=True)
    used = np.asarray(used)
    assert used.shape[1] == 5 and used[:2, -1].all()  # the first start, 3 corners, the extra
    again = coin_solve(updated, targets)
    np.testing.assert_array_equal(again.status, sol.status)
    np.testing.assert_allclose(again.eta, sol.eta, atol=2e-9)


@pytest.mark.slow
def test_one_start_per_target_is_global_on_planar3():
    """Measured 2026-12-16: 25 rays x 128 samples, 1 start per target (no other families)
    reaches the 1024-seed reference on every one of 2,000 targets (bench/global_convergence)."""
    arm = preset("planar3")
    table = train(arm)
    targets = random_targets(arm, TASKS, seed=12)
    reference = multistart_solve(arm, targets, n_seeds=1024, seed=1)
    assert np.all(reaches_reference(coin_solve(table, targets), reference))
