"""The 3-D closed loop (Fig 8 over a support polygon) on turntable4 mounted 0.6 m above the
floor on a 40 kg base: lifting 25 kg at 1.2 m tips the robot over its front edge without
adaptation, and the base move of eq 21 (generalised) keeps every margin above zero when
delta_eta leaves room for the base's own braking; the
margins against the centre of mass; the inertial loads of a robot at rest are zero."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import mobile, spatial

FRONT = 1  # edges of the polygon below, counter-clockwise from -z: -z, +x, +z, -x
TOL = 1e-9


@pytest.fixture(scope="module")
def case():
    arm = spatial.spatial_presets()["turntable4"]
    arm = dataclasses.replace(arm, origin_xyz=arm.origin_xyz.at[0].set(jnp.array([0.0, 0.6, 0.0])),
                              base_mass=jnp.asarray(40.0), base_com=jnp.array([-0.1, 0.3, 0.0]))
    polygon = mobile.support_polygon([[-0.4, -0.3], [0.2, -0.3], [0.2, 0.3], [-0.4, 0.3]])
    return mobile.Case(arm, polygon, jnp.array([1.2, 0.4, 0.1]), steps=200)


def scenario(**changes):
    fields = dict(load_mass=25.0, ramp_time=3.0, base_mass=40.0, delta_eta=6.0, force_noise=0.0,
                  max_accel=1.5, pull_tilt=0.0, pull_azimuth=0.0, seed=0)
    return mobile.make_scenario(**{**fields, **changes})


def test_static_margins_are_the_centre_of_mass_inside_the_polygon(case):
    """Without a load every margin is the robot's weight times the distance of its centre of
    mass inside the edge (hand formula on the polygon's outward normals)."""
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.0, 1.0, (5, case.arm.n)):
        q = jnp.asarray(q)
        m = np.asarray(mobile.margins(case, q, jnp.zeros(3)))
        com = np.asarray(mobile.centre_of_mass(case.arm, q))[[0, 2]]
        total = float(case.arm.base_mass + jnp.sum(case.arm.link_masses))
        v = np.asarray(case.support.vertices)
        edge = np.roll(v, -1, 0) - v
        normal = np.stack([edge[:, 1], -edge[:, 0]], 1) / np.linalg.norm(edge, axis=1)[:, None]
        np.testing.assert_allclose(m, total * np.sum((v - com) * normal, 1), atol=TOL)


def test_a_robot_at_rest_has_no_inertial_loads(case):
    q = jnp.asarray(np.linspace(-0.5, 0.5, case.arm.n))
    forces, _, moment = mobile.inertial_loads(case.arm, q, q, q, jnp.zeros(2), 0.02)
    np.testing.assert_allclose(forces, 0.0, atol=TOL)
    np.testing.assert_allclose(moment, 0.0, atol=TOL)


@pytest.mark.slow
def test_adaptation_keeps_the_robot_upright_where_the_fixed_base_tips(case):
    q0 = mobile.initial_posture(case)
    assert float(jnp.min(mobile.margins(case, q0, jnp.zeros(3)))) > 0
    fixed = mobile.summarize(mobile.simulate(case, scenario(), q0, adapt=False))
    assert bool(fixed.tipped) and int(fixed.tip_edge) == FRONT
    run = mobile.simulate(case, scenario(), q0, adapt=True)
    adapted = mobile.summarize(run)
    assert not bool(adapted.tipped) and float(adapted.min_margin) > 0
    assert int(adapted.solver_failures) == 0
    assert float(adapted.travel) > 0.01  # it had to move the base to stay upright
    # a margin of 3 kg m does not cover the forward moment of the base braking at its goal
    # (measured: smallest margin -1.75 kg m, 2.96 with 6 kg m)
    thin = mobile.summarize(mobile.simulate(case, scenario(delta_eta=3.0), q0, adapt=True))
    assert bool(thin.tipped) and float(thin.min_margin) < 0
    # the posture still reaches the object, which the base's travel moved in the robot frame
    tips = jax.vmap(spatial.forward_kinematics, (None, 0))(case.arm, run.q)
    shifted = case.target - jnp.stack([run.base[:, 0], 0 * run.base[:, 0], run.base[:, 1]], 1)
    np.testing.assert_allclose(tips[1:], shifted[1:], atol=1e-6)


@pytest.mark.slow
def test_an_active_floor_moves_the_posture_within_the_joint_step_bound(case):
    """With the floor at 0.33 m the shoulder's next joint origin comes down onto it at about
    0.9 s; from there the constrained optimum moves 0.15 rad per sample (the wrist leaves its
    straight posture as sqrt(t - t0)), whose finite-difference loads tip the robot, and the
    branch it follows later ends (Newton fails). Bounding the change per sample to 0.05 rad
    (the update cut short, the tip catching up over the next samples) keeps it upright."""
    bound = 0.05
    floored = dataclasses.replace(case, support=mobile.support_polygon(
        np.asarray(case.support.vertices), floor=0.33))
    q0 = mobile.initial_posture(floored)
    heights = jax.vmap(spatial.joint_heights, (None, 0))

    def step_sizes(q):
        d = jnp.diff(jnp.concatenate([q0[None], q]), axis=0)
        return np.asarray(jnp.max(jnp.abs(jnp.angle(jnp.exp(1j * d))), 1))

    free = mobile.simulate(floored, scenario(), q0, adapt=True)
    assert float(np.max(step_sizes(free.q))) > 3 * bound  # the unbounded update jumps
    run = mobile.simulate(dataclasses.replace(floored, max_joint_step=bound), scenario(), q0,
                          adapt=True)
    h = np.asarray(heights(floored.arm, run.q)) - 0.33
    assert np.min(h) > -TOL
    assert np.sum(np.min(h, 1) < 1e-6) > 50  # the floor is active over many samples
    steps = step_sizes(run.q)
    assert np.max(steps) <= bound + TOL
    cut = np.asarray(run.limited)
    np.testing.assert_allclose(steps[cut], bound, atol=TOL)  # cut exactly to the bound
    summary = mobile.summarize(run)
    assert int(summary.solver_failures) == 0
    assert not bool(summary.tipped) and float(summary.min_margin) > 0
    # where the update was not cut the tip is on the (moving) object, where it was it lags
    tips = np.asarray(jax.vmap(spatial.forward_kinematics, (None, 0))(floored.arm, run.q))
    shifted = np.asarray(floored.target) - np.stack(
        [run.base[:, 0], 0 * run.base[:, 0], run.base[:, 1]], 1)
    err = np.linalg.norm(tips - shifted, axis=1)
    assert cut.any() and np.max(err[~cut]) < 1e-6 and np.max(err[cut]) > 1e-3
