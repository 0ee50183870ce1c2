"""Spatial chains, the dense KKT Newton, spatial COIN and tracking."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm

from coin_jax import preset, spatial as sp
from coin_jax.spatial import tracking
from coin_jax.planar import forward_kinematics as planar_fk
from coin_jax.planar import tilting_moment as planar_eta
from coin_jax import reaches_reference
from coin_jax import Status

REFERENCE_TOL = 1e-6  # kg m: COIN reaches the multistart optimum when eta <= eta_ref + this
N_TARGETS = 8         # COIN batch and tracking share one compiled shape


@pytest.fixture(scope="module")
def arm11():
    return sp.spatial_presets()["spatial11"]


@pytest.fixture(scope="module")
def table11(arm11):
    # 6 rays (the horizon ring and the poles) instead of the default 22, and an over-the-top
    # map from 2,000 targets instead of 10,000: the targets here are in front of the arm, and
    # the test budget is small (the defaults: bench/)
    return sp.train(arm11, n_samples=16, n_seeds=24, directions=sp.sphere_directions(3, 4),
                    map_targets=2000)


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _fk_homogeneous(chain, q):
    """Independent FK: 4x4 products with rotations by the matrix exponential. Every joint's
    moved frame (4, 4) and the tip (3,)."""
    t, frames = np.eye(4), []
    for i in range(chain.n):
        step = np.eye(4)
        step[:3, :3] = np.asarray(chain.origin_rot[i]) @ expm(_skew(np.asarray(chain.axes[i])) * q[i])
        step[:3, 3] = np.asarray(chain.origin_xyz[i])
        t = t @ step
        frames.append(t)
    return np.stack(frames), (t @ np.r_[np.asarray(chain.tip_xyz), 1.0])[:3]


def _rotated_chain(rng, n):
    """Random offsets, oblique axes and fixed rotations (the presets' are axis-aligned)."""
    rots = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    rots *= np.sign(np.linalg.det(rots))[:, None, None]  # proper rotations
    return sp.SpatialChain.create(rng.uniform(-0.3, 0.3, (n, 3)), rng.normal(size=(n, 3)),
                                  np.ones(n), np.zeros((n, 3)), rng.uniform(-0.2, 0.2, 3),
                                  origin_rot=rots)


def test_validation_names_the_joint_or_link():
    good = dict(origin_xyz=np.zeros((4, 3)), axes=np.tile([0.0, 0, 1], (4, 1)),
                link_masses=np.ones(4), link_coms=np.zeros((4, 3)), tip_xyz=[1.0, 0, 0],
                joint_names=["a", "b", "c", "d"])
    sp.SpatialChain.create(**good)
    with pytest.raises(ValueError, match="joint 'c'.*axis"):
        sp.SpatialChain.create(**{**good, "axes": np.array([[0, 0, 1], [0, 0, 1], [0, 0, 0],
                                                            [0, 0, 1.0]])})
    with pytest.raises(ValueError, match="joint 'b'.*mass"):
        sp.SpatialChain.create(**{**good, "link_masses": [1.0, -1.0, 1.0, 1.0]})
    rot = np.tile(np.eye(3), (4, 1, 1))
    rot[3] *= 2
    with pytest.raises(ValueError, match="joint 'd'.*rotation"):
        sp.SpatialChain.create(**good, origin_rot=rot)
    with pytest.raises(ValueError, match="link_coms"):
        sp.SpatialChain.create(**{**good, "link_coms": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="at least 4 joints"):
        sp.SpatialChain.create(**{**good, "axes": np.tile([0.0, 0, 1], (3, 1))})


def test_fk_matches_homogeneous_transforms(arm11):
    rng = np.random.default_rng(0)
    for chain in (arm11, _rotated_chain(rng, 7)):
        q = rng.uniform(-np.pi, np.pi, chain.n)
        frames, tip = _fk_homogeneous(chain, q)
        rots, origins = sp.joint_frames(chain, q)
        np.testing.assert_allclose(rots, frames[:, :3, :3], atol=1e-12)
        np.testing.assert_allclose(origins, frames[:, :3, 3], atol=1e-12)
        np.testing.assert_allclose(sp.forward_kinematics(chain, q), tip, atol=1e-12)
        np.testing.assert_allclose(sp.tip_transform(chain, q)[:3, 3], tip, atol=1e-12)


def test_planar_chain_reproduces_planar_eta_and_fk():
    arm = preset("planar4")
    chain = sp.chain_from_planar(arm)
    theta = np.random.default_rng(1).uniform(-np.pi, np.pi, (5, arm.n))
    for t in theta:
        q_abs = np.cumsum(t)
        np.testing.assert_allclose(sp.tilting_moment(chain, t), planar_eta(arm, q_abs), atol=1e-12)
        tip = sp.forward_kinematics(chain, t)
        np.testing.assert_allclose(tip[:2], planar_fk(arm, q_abs), atol=1e-12)
        assert abs(float(tip[2])) < 1e-12


def test_tipping_axis_choice(arm11):
    q = np.random.default_rng(2).uniform(-1, 1, arm11.n)
    eta = sp.tilting_moment(arm11, q)
    flipped = sp.TippingAxis(jnp.zeros(3), jnp.array([0.0, 0, -1]))
    np.testing.assert_allclose(sp.tilting_moment(arm11, q, flipped), -eta, atol=1e-12)
    shift = 0.4  # an axis 0.4 m ahead: every weight's lever arm shrinks by 0.4 m
    ahead = sp.TippingAxis(jnp.array([shift, 0.0, 0.0]), jnp.array([0.0, 0, 1]))
    np.testing.assert_allclose(sp.tilting_moment(arm11, q, ahead), eta - shift * arm11.total_mass,
                               atol=1e-12)


def test_external_loads_by_hand(arm11):
    """eq 1's external terms about the lateral axis: a payload m at the tip adds m x_tip, an
    external moment k about +z lowers eta by k (eta = -z . moment)."""
    q = np.random.default_rng(5).uniform(-1, 1, arm11.n)
    payload, k = 2.5, 0.7
    loaded = dataclasses.replace(arm11, tip_force=jnp.array([0.0, -payload, 0.0]),
                                 external_moment=jnp.array([0.0, 0.0, k]))
    x_tip = float(sp.forward_kinematics(arm11, q)[0])
    np.testing.assert_allclose(sp.tilting_moment(loaded, q),
                               sp.tilting_moment(arm11, q) + payload * x_tip - k, atol=1e-12)


@pytest.mark.slow
def test_closed_form_derivatives_match_autodiff_and_finite_differences(arm11):
    # with external loads too: the weights-only case is the special case of zero loads
    arm11 = dataclasses.replace(arm11, tip_force=jnp.array([0.3, -1.5, 0.8]),
                                external_moment=jnp.array([0.2, -0.1, 0.4]))
    rng = np.random.default_rng(3)
    q, lam, target = rng.uniform(-2, 2, arm11.n), rng.normal(size=3), np.array([0.8, 0.5, 0.2])
    axis = sp.TippingAxis(jnp.array([0.1, 0.0, 0.2]), jnp.array([0.6, 0.0, 0.8]))
    grad, hess, h, jac = sp.lagrangian_derivatives(arm11, q, lam, target, axis)
    np.testing.assert_allclose(grad, jax.grad(sp.lagrangian, 1)(arm11, q, lam, target, axis),
                               atol=1e-12)
    np.testing.assert_allclose(hess, jax.hessian(sp.lagrangian, 1)(arm11, q, lam, target, axis),
                               atol=1e-12)
    np.testing.assert_allclose(h, sp.constraint(arm11, q, target), atol=1e-12)
    np.testing.assert_allclose(jac, jax.jacfwd(sp.forward_kinematics, 1)(arm11, q), atol=1e-12)
    eps = 1e-6
    g = jax.jit(lambda x: sp.lagrangian_derivatives(arm11, x, lam, target, axis)[0])
    fd = np.stack([(g(q + eps * e) - g(q - eps * e)) / (2 * eps) for e in np.eye(arm11.n)])
    np.testing.assert_allclose(hess, fd, atol=1e-7)


def test_coin_centre_requires_yaw_then_intersecting_pitch():
    with pytest.raises(ValueError, match="vertical .*yaw"):
        sp.coin_centre(sp.chain_from_planar(preset("planar4")))
    chain = sp.spatial_presets()["turntable4"]
    origins = np.asarray(chain.origin_xyz).copy()
    origins[1, 0] = 0.05  # pitch axis 5 cm ahead of the yaw axis
    with pytest.raises(ValueError, match="meet the yaw axis"):
        sp.coin_centre(sp.SpatialChain.create(
            origins, chain.axes, chain.link_masses, chain.link_coms, chain.tip_xyz))


def _targets(centre):
    rng = np.random.default_rng(4)
    d = rng.normal(size=(N_TARGETS - 2, 3))
    d[:, 0] = np.abs(d[:, 0]) + 0.5  # in front of the arm
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    good = centre + d * rng.uniform(1.0, 1.8, (N_TARGETS - 2, 1))
    return np.concatenate([good, [[np.nan, 0, 0], [10.0, 0, 0]]])


def test_rotation_alone_puts_the_training_tip_on_the_target(arm11, table11):
    targets = _targets(table11.centre)[:-2]
    starts = jax.jit(jax.vmap(functools.partial(sp.warm_starts, n_neighbours=0),  # the rays'
                              (None, None, None, 0)))  # one compile, not eager
    q0, _ = starts(arm11, table11.device, jnp.asarray(table11.centre), jnp.asarray(targets))
    fk = jax.jit(jax.vmap(jax.vmap(sp.forward_kinematics, (None, 0)), (None, 0)))
    tips = np.asarray(fk(arm11, q0)) - table11.centre  # (T, C, 3): every candidate, both turns
    direction = (targets - table11.centre) / np.linalg.norm(targets - table11.centre, axis=1,
                                                             keepdims=True)
    expected = direction[:, None] * np.linalg.norm(tips, axis=-1, keepdims=True)
    np.testing.assert_allclose(tips, expected, atol=1e-9)


def test_coin_matches_multistart_and_reports_failures(arm11, table11):
    targets = _targets(table11.centre)
    sol = sp.coin_solve(table11, targets)
    status = np.asarray(sol.status)
    assert status[-2] == Status.NONFINITE and status[-1] == Status.UNREACHABLE
    good = slice(0, N_TARGETS - 2)
    assert np.all(status[good] == Status.CONVERGED)
    tips = jax.vmap(sp.forward_kinematics, (None, 0))(arm11, jnp.asarray(sol.q[good]))
    np.testing.assert_allclose(tips, targets[good], atol=1e-9)
    ref = sp.multistart_solve(arm11, targets[good], n_seeds=table11.n_seeds)
    ours = jax.tree_util.tree_map(lambda x: np.asarray(x)[good], sol)
    assert np.all(reaches_reference(ours, ref, REFERENCE_TOL))


def test_key_points_are_every_stride_th_waypoint_and_the_last():
    np.testing.assert_array_equal(tracking.key_points(10, 4), [0, 4, 8, 9])
    np.testing.assert_array_equal(tracking.key_points(9, 4), [0, 4, 8])
    np.testing.assert_array_equal(tracking.key_points(3, 8), [0, 2])
    np.testing.assert_array_equal(tracking.key_points(1, 8), [0])
    np.testing.assert_array_equal(tracking.key_points(4, 1), [0, 1, 2, 3])
    with pytest.raises(ValueError, match="stride"):
        tracking.key_points(4, 0)


def test_keyed_tracking_reaches_coin_at_every_waypoint(table11):
    """Keys are coin_solve's own answers; the waypoints between them, solved from the keys'
    optima, reach coin mode's eta (the per-waypoint global COIN) and satisfy the constraint."""
    points = tracking.line(N_TARGETS, table11.centre, 1.4, 0.3)
    keyed = tracking.track(table11, points, mode="keyed", stride=3).solution
    coin = tracking.track(table11, points, mode="coin").solution
    assert np.all(coin.status == Status.CONVERGED) and np.all(keyed.status == Status.CONVERGED)
    assert np.all(keyed.eta <= coin.eta + REFERENCE_TOL), keyed.eta - coin.eta
    keys = tracking.key_points(N_TARGETS, 3)
    np.testing.assert_array_equal(keyed.q[keys], np.asarray(sp.coin_solve(table11, points[keys]).q))
    tips = jax.vmap(sp.forward_kinematics, (None, 0))(table11.arm, jnp.asarray(keyed.q))
    np.testing.assert_allclose(tips, points, atol=1e-9)


@pytest.mark.slow
def test_tracking_modes_satisfy_the_constraints(arm11, table11):
    points = tracking.trefoil(N_TARGETS, table11.centre, 1.4, 0.12)
    for mode in tracking.MODES:
        result = tracking.track(table11, points, mode=mode)
        assert np.all(result.solution.status == Status.CONVERGED), mode
        tips = jax.vmap(sp.forward_kinematics, (None, 0))(arm11, jnp.asarray(result.solution.q))
        np.testing.assert_allclose(tips, points, atol=1e-9)
    with pytest.raises(ValueError, match="mode"):
        tracking.track(table11, points, mode="bogus")


@pytest.mark.slow
def test_keyed_tracking_solves_a_waypoint_its_keys_fail_by_coin(table11):
    """A waypoint between keys that Newton from the keys cannot solve (here: not finite) goes
    to coin_solve, whose status it gets; its neighbours are unaffected."""
    points = tracking.line(N_TARGETS, table11.centre, 1.4, 0.3)
    points[4] = np.nan
    sol = tracking.track(table11, points, mode="keyed", stride=3).solution
    assert sol.status[4] == Status.NONFINITE
    assert np.all(np.delete(sol.status, 4) == Status.CONVERGED)
