"""Arm model, kinematics, tilting moment (eq 1-6) and the rotation identities (eq 9-14)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import (PlanarArm, absolute_to_relative, arm_from_dict, com_positions, constraint,
                      forward_kinematics, jacobian, lagrangian, lagrangian_derivatives, load_arm,
                      moment_coefficients, preset, preset_names, relative_to_absolute, save_arm,
                      tilting_moment, tilting_moment_direct)

ROUNDOFF = 1e-12  # float64 sums of a few O(1) terms


def random_arm(rng, n):
    lengths = rng.uniform(0.1, 1.0, n)
    return PlanarArm.create(lengths, rng.uniform(0.0, 5.0, n), lengths * rng.uniform(0, 1, n))


def test_presets_are_valid_and_the_case_study_reaches_the_circle():
    for name in preset_names():
        assert preset(name).n >= 3
    arm = preset("planar4")
    assert arm.inner_reach < 1.4 < arm.reach


def test_eta_from_coefficients_equals_direct_sum_of_com_moments():
    rng = np.random.default_rng(0)
    for n in (3, 4, 7):
        arm = random_arm(rng, n)
        q = rng.uniform(-np.pi, np.pi, (50, n))
        np.testing.assert_allclose(tilting_moment(arm, q), tilting_moment_direct(arm, q),
                                   atol=ROUNDOFF)


def test_moment_coefficients_by_hand():
    arm = preset("planar4")  # l = [.5 .5 .4 .3], M = [4 3 2 1], COM mid-link
    expected = [4 * .25 + 6 * .5, 3 * .25 + 3 * .5, 2 * .2 + 1 * .4, 1 * .15]
    np.testing.assert_allclose(moment_coefficients(arm), expected, atol=ROUNDOFF)


def test_fk_com_and_jacobian_by_hand_and_autodiff():
    arm = preset("planar4")
    q = jnp.array([0.3, -0.2, 1.1, 0.5])
    l = np.array([0.5, 0.5, 0.4, 0.3])
    np.testing.assert_allclose(forward_kinematics(arm, q),
                               [np.sum(l * np.cos(q)), np.sum(l * np.sin(q))], atol=ROUNDOFF)
    g = com_positions(arm, q)
    np.testing.assert_allclose(g[1], l[0] * np.array([np.cos(q[0]), np.sin(q[0])])
                               + l[1] / 2 * np.array([np.cos(q[1]), np.sin(q[1])]), atol=ROUNDOFF)
    np.testing.assert_allclose(jacobian(arm, q), jax.jacfwd(lambda x: forward_kinematics(arm, x))(q),
                               atol=ROUNDOFF)


def test_closed_form_lagrangian_derivatives_match_autodiff():
    rng = np.random.default_rng(1)
    arm = random_arm(rng, 5)
    q, lam, target = rng.normal(size=5), rng.normal(size=2), rng.normal(size=2)
    grad, diag = lagrangian_derivatives(arm, jnp.cos(q), jnp.sin(q), lam)
    np.testing.assert_allclose(grad, jax.grad(lagrangian, 1)(arm, q, lam, target), atol=ROUNDOFF)
    hess = jax.hessian(lagrangian, 1)(arm, q, lam, target)
    np.testing.assert_allclose(hess, np.diag(diag), atol=ROUNDOFF)


def test_rotation_identities_eq_9_11_and_14():
    """Rotating every link by beta: eta and h transform as eq 9/11 and eq 14."""
    rng = np.random.default_rng(2)
    arm = random_arm(rng, 4)
    a = np.asarray(moment_coefficients(arm))
    q_star = rng.uniform(-np.pi, np.pi, 4)
    target = rng.normal(size=2)
    for beta in np.linspace(-np.pi, np.pi, 13):
        eta0, h0 = tilting_moment(arm, q_star), constraint(arm, q_star, target)
        # eq 9 (and eq 11 with the signed sines: eq 10's square root assumes sin q_i* >= 0)
        eq9 = eta0 * np.cos(beta) - np.sum(a * np.sin(q_star)) * np.sin(beta)
        assert abs(tilting_moment(arm, q_star + beta) - eq9) < ROUNDOFF
        # eq 14 for the target rotated with the arm: P_beta = Rot(beta) P
        rot = np.array([[np.cos(beta), -np.sin(beta)], [np.sin(beta), np.cos(beta)]])
        h_beta = constraint(arm, q_star + beta, rot @ target)
        np.testing.assert_allclose(h_beta, rot @ np.asarray(h0), atol=ROUNDOFF)


def test_eq_10_square_root_form_holds_only_where_sines_are_non_negative():
    arm = preset("planar4")
    a = np.asarray(moment_coefficients(arm))
    q = np.array([0.4, 1.0, 2.0, 0.1])  # all sines positive
    assert np.allclose(a * np.sin(q), np.sqrt(a ** 2 - (a * np.cos(q)) ** 2))
    q[1] = -1.0
    assert not np.allclose(a * np.sin(q), np.sqrt(a ** 2 - (a * np.cos(q)) ** 2))


def test_absolute_relative_round_trip():
    q = np.random.default_rng(3).normal(size=(10, 6))
    np.testing.assert_allclose(relative_to_absolute(absolute_to_relative(q)), q, atol=ROUNDOFF)
    np.testing.assert_allclose(absolute_to_relative(q)[:, 1], q[:, 1] - q[:, 0], atol=ROUNDOFF)


@pytest.mark.parametrize("field, kwargs, fragment", [
    ("link_lengths", dict(link_lengths=[0.5, -0.1, 0.3], link_masses=[1, 1, 1]), "positive"),
    ("link_masses", dict(link_lengths=[0.5, 0.5, 0.3], link_masses=[1, -1, 1]), "non-negative"),
    ("com_offsets", dict(link_lengths=[0.5, 0.5, 0.3], link_masses=[1, 1, 1],
                         com_offsets=[0.1, 0.6, 0.1]), "[0, link_length]"),
    ("link_masses", dict(link_lengths=[0.5, 0.5, 0.3], link_masses=[1, 1]), "expected 3"),
    ("link_lengths", dict(link_lengths=[0.5, np.nan, 0.3], link_masses=[1, 1, 1]), "finite"),
    ("link_masses", dict(link_lengths=[0.5, 0.5, 0.3], link_masses=[1, np.inf, 1]), "finite"),
    ("link_lengths", dict(link_lengths=[0.5, 0.5], link_masses=[1, 1]), "at least 3"),
    ("joint_limits", dict(link_lengths=[0.5, 0.5, 0.3], link_masses=[1, 1, 1],
                          joint_limits=[[0, 1], [1, 0], [0, 1]]), "lo < hi"),
    ("link_lengths", dict(link_lengths="abc", link_masses=[1, 1, 1]), "numbers"),
])
def test_invalid_parameters_name_the_field(field, kwargs, fragment):
    with pytest.raises(ValueError) as err:
        PlanarArm.create(**kwargs)
    assert str(err.value).startswith(field) and fragment in str(err.value)


def test_json_round_trip_and_errors(tmp_path):
    arm = PlanarArm.create([0.5, 0.4, 0.3], [2, 1, 0.5], [0.2, 0.2, 0.1],
                           joint_limits=[[-3, 3], [-2, 2], [-1, 1]], name="mine",
                           base={"mass": 40, "com": [-0.2, 0.1], "pivot": [0.3, 0.0]})
    path = tmp_path / "arm.json"
    save_arm(arm, path)
    back = load_arm(path)
    assert back.to_dict() == arm.to_dict()
    with pytest.raises(ValueError, match="unknown keys"):
        arm_from_dict({**arm.to_dict(), "colour": "red"})
    with pytest.raises(ValueError, match="link_masses: missing"):
        arm_from_dict({"link_lengths": [1, 1, 1]})
    bad = tmp_path / "bad.json"
    bad.write_text('{"link_lengths": [1, 1,')
    with pytest.raises(ValueError, match=f"{bad}: invalid JSON at line 1"):
        load_arm(bad)
