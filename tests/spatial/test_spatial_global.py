"""Global spatial COIN: rays over the sphere, fallback, online table updates."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import spatial as sp
from coin_jax.spatial.geometry import pitch_circle
from coin_jax import SolvePath
from coin_jax import reaches_reference
from coin_jax import Solution, Status

ETA_TOL = 1e-6        # kg m: reaching the multistart optimum (as reaches_reference)
SAME_TRAINING = 1e-9  # rad / multiplier units: ray 0 of a multi-ray table vs one-ray training
ROTATION_TOL = 1e-9   # m: the turned tip on the target's direction
N_SAMPLES, N_SEEDS = 12, 16   # small training, turntable4 (the cheapest preset)
REFERENCE_SEEDS = 32          # independent reference: another seed stream (bench: 32 seeds
                              # reach the 128-seed optimum on 200/200 turntable4 targets)


@pytest.fixture(scope="module")
def chain():
    return sp.spatial_presets()["turntable4"]


@pytest.fixture(scope="module")
def table(chain):
    return sp.train(chain, n_samples=N_SAMPLES, n_seeds=N_SEEDS)


@pytest.fixture(scope="module")
def one_ray(chain):
    """The paper's one-ray training, turned both ways everywhere (no over-the-top map)."""
    return sp.train(chain, n_samples=N_SAMPLES, n_seeds=N_SEEDS, directions=sp.X_AXIS,
                    map_targets=0)


@pytest.fixture(scope="module")
def workspace(table):
    """Random targets over the whole workspace, then an unreachable and a non-finite one,
    their independent multistart reference and where it found a strict minimum (one target
    batch for every test: one compiled shape per method)."""
    rng = np.random.default_rng(7)
    d = rng.normal(size=(96, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    targets = table.centre + d * rng.uniform(table.radii[0], table.radii[-1], (96, 1))
    targets = np.concatenate([targets, [[9.0, 0.0, 0.0], [np.inf, 1.0, 0.0]]])
    ref = sp.multistart_solve(table.arm, targets, n_seeds=REFERENCE_SEEDS, seed=1)
    return targets, ref, np.asarray(ref.status) == Status.CONVERGED


def subset(solution, index):
    return Solution(*(np.asarray(a)[index] for a in solution))


def test_sphere_directions_start_on_the_x_axis_and_cover_the_sphere():
    d = sp.sphere_directions(5, 8)
    np.testing.assert_allclose(d[0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert len(d) == 8 + 2 * 6 + 2  # horizon, two rings at +-45 deg, two poles
    probe = np.random.default_rng(0).normal(size=(500, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    assert np.degrees(np.arccos(np.max(probe @ d.T, axis=1))).max() < 40.0
    np.testing.assert_array_equal(sp.sphere_directions(1, 1), sp.X_AXIS)
    with pytest.raises(ValueError, match="n_elevations"):
        sp.sphere_directions(4, 8)


@pytest.mark.slow
def test_multi_ray_training_reproduces_the_one_ray_samples_on_ray_0(table, one_ray, workspace):
    assert len(table.directions) > 1 and len(one_ray.directions) == 1
    np.testing.assert_allclose(table.directions[0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(table.radii, one_ray.radii)
    np.testing.assert_allclose(table.q[0], one_ray.q[0], atol=SAME_TRAINING)
    np.testing.assert_allclose(table.lam[0], one_ray.lam[0], atol=SAME_TRAINING)
    np.testing.assert_allclose(table.eta[0], one_ray.eta[0], atol=SAME_TRAINING)
    np.testing.assert_array_equal(table.jumps[0], one_ray.jumps[0])
    targets = workspace[0]  # the paper method reads ray 0 alone: the same warm starts
    np.testing.assert_allclose(sp.coin_solve(table, targets, method="paper").eta,
                               sp.coin_solve(one_ray, targets, n_neighbours=0).eta,
                               atol=SAME_TRAINING)


def test_both_turns_put_any_posture_on_the_target_direction(chain, table):
    """turntable4's pitch axes are normal to its arm plane, so the pitch turn is exact for
    every posture and elevation; the two roots are different postures."""
    rng = np.random.default_rng(3)
    centre = jnp.asarray(table.centre)
    turn = jax.jit(sp.rotate_posture, static_argnums=5)
    for q, u in zip(rng.uniform(-np.pi, np.pi, (6, chain.n)), rng.normal(size=(6, 3))):
        u = u / np.linalg.norm(u)
        beta, gamma = np.arcsin(u[1]), np.arctan2(u[2], u[0])
        radius = np.linalg.norm(sp.forward_kinematics(chain, q) - table.centre)
        turned = [turn(chain, centre, jnp.asarray(q), beta, gamma, flip) for flip in (False, True)]
        for t in turned:
            np.testing.assert_allclose(sp.forward_kinematics(chain, t), table.centre + radius * u,
                                       atol=ROTATION_TOL)
        assert np.max(np.abs(np.asarray(turned[0] - turned[1]))) > 0.1


def test_pitch_circle_from_a_known_tip_is_the_kinematic_one():
    """The warm start ranks rays by their nominal tips; given the true tip, the shortcut (no
    kinematics beyond joint 2) is the full computation."""
    chain = sp.spatial_presets()["spatial11"]
    centre = jnp.asarray(sp.coin_centre(chain))
    for q in np.random.default_rng(5).uniform(-np.pi, np.pi, (4, chain.n)):
        full = pitch_circle(chain, centre, jnp.asarray(q))
        known = pitch_circle(chain, centre, jnp.asarray(q), sp.forward_kinematics(chain, q))
        for a, b in zip(full, known):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_targets_that_defeat_the_one_ray_warm_start_are_solved_by_the_default(table, one_ray,
                                                                               workspace):
    targets, ref, found = workspace
    paper = reaches_reference(sp.coin_solve(one_ray, targets), ref, ETA_TOL, where=found)
    defeated = found & ~paper
    assert defeated.any()  # found by search over random targets, not hard-coded
    default = reaches_reference(sp.coin_solve(table, targets), ref, ETA_TOL, where=found)
    assert np.all(default[defeated])


@pytest.mark.slow
def test_fallback_is_recorded_and_the_updated_table_needs_it_no_more(one_ray, workspace):
    """The one-ray table fails off-axis; the fallback's answers, stored as extra samples,
    warm-start the same queries directly. Unreachable and non-finite targets are not retried."""
    targets, ref, found = workspace
    first, path = sp.solve_with_fallback(one_ray, targets,
                                                 fallback_seeds=REFERENCE_SEEDS)
    assert first.status[-2:].tolist() == [Status.UNREACHABLE, Status.NONFINITE]
    assert path[-2:].tolist() == [SolvePath.WARM_START] * 2
    rescued = np.flatnonzero(path == SolvePath.FALLBACK)
    assert rescued.size > 0 and np.all(found[rescued])
    assert np.all(first.status[rescued] == Status.CONVERGED)
    assert np.all(reaches_reference(subset(first, rescued), subset(ref, rescued), ETA_TOL))
    warm = found & (path == SolvePath.WARM_START)
    assert np.all(first.status[warm] == Status.CONVERGED)

    updated = one_ray.with_extra_samples(targets[rescued], first.q[rescued], first.lam[rescued])
    assert updated.extra_q.shape == (rescued.size, one_ray.arm.n)
    again, path = sp.solve_with_fallback(updated, targets[rescued])
    assert np.all(path == SolvePath.WARM_START)
    assert np.all(again.status == Status.CONVERGED)
    np.testing.assert_allclose(again.eta, first.eta[rescued], atol=ETA_TOL)
    tips = jax.vmap(sp.forward_kinematics, (None, 0))(updated.arm, jnp.asarray(again.q))
    np.testing.assert_allclose(tips, targets[rescued], atol=1e-9)


def test_extra_samples_are_validated(table):
    with pytest.raises(ValueError, match="extra samples"):
        table.with_extra_samples(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
