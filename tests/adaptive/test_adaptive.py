"""Section III: eq 20 margin, eq 21 displacement, eq 22-23 inertial terms, closed loop, and
the `coin-jax adapt` command."""

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import PlanarArm, com_positions, forward_kinematics
from coin_jax.adaptive import (case_study, grid_scenarios, initial_posture, simulate,
                               summarize, sweep)
from coin_jax.adaptive.stability import (GRAVITY, arm_moment, balancing_displacement, base_moment,
                                inertial_moment, inertial_moment_angular,
                                inertial_moment_linear, min_norm_lever_arm, planar_to_3d,
                                rod_inertia, rotation_z, second_difference, skew,
                                stability_margin, wrench_moment)

TOL = 1e-12  # kg m: round-off of the exact balances (eq 20, 21)


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.create([0.6, 0.5, 0.4], [5.0, 3.0, 2.0])


def _margin(arm, q, pivot, base_mass, base_com, tip, force_0, moment_0=None):
    """Eq 20 with the wrench handed to the sensor frame n, as the controller receives it."""
    rt = jnp.swapaxes(rotation_z(q[..., -1]), -1, -2)
    to_n = lambda v: None if v is None else jnp.einsum("...ij,...j->...i", rt, v)  # noqa: E731
    return stability_margin(base_moment(base_mass, base_com, pivot),
                            arm_moment(arm.link_masses, com_positions(arm, q), pivot),
                            wrench_moment(tip, pivot, q[..., -1], to_n(force_0), to_n(moment_0)))


def test_eq20_margin_matches_hand_computation(arm):
    # stretched horizontal arm: COMs at 0.3, 0.85, 1.3 m; tip at 1.5 m on the joint's height
    q = jnp.zeros(3)
    pivot, com, m0 = jnp.array([0.1, -0.65]), jnp.array([-0.3, -0.45]), 60.0
    fx, fy, mz = 2.0, -35.0, 0.7
    tip = forward_kinematics(arm, q)
    got = _margin(arm, q, pivot, m0, com, tip, jnp.array([fx, fy, 0.0]),
                  jnp.array([0.0, 0.0, mz]))
    stabilising = m0 * (0.1 - -0.3)
    tilting = 5 * (0.3 - 0.1) + 3 * (0.85 - 0.1) + 2 * (1.3 - 0.1)   # arm weight
    tilting -= (1.5 - 0.1) * fy - (0.0 - -0.65) * fx + mz             # -z of the tip wrench
    assert abs(float(got) - (stabilising - tilting)) < TOL


def test_eq20_broadcasts_over_samples_and_scenarios(arm):
    q = jnp.linspace(-1, 1, 12).reshape(4, 3)
    pivot, com = jnp.array([0.1, -0.65]), jnp.array([-0.3, -0.45])
    masses = jnp.array([40.0, 60.0, 80.0])[:, None]            # scenarios x samples
    force = jnp.stack([jnp.zeros(4), -jnp.arange(4.0), jnp.zeros(4)], -1)
    tip = forward_kinematics(arm, q)
    batched = _margin(arm, q, pivot, masses, com, tip, force)
    loop = [[float(_margin(arm, q[k], pivot, masses[s, 0], com, tip[k], force[k]))
             for k in range(4)] for s in range(3)]
    assert batched.shape == (3, 4)
    np.testing.assert_allclose(batched, loop, atol=TOL)


def test_eq21_displacement_restores_delta_eta(arm):
    """Moving the base forward by d (the object fixed, eq 21's arm moment fixed) leaves the
    margin equal to delta_eta; the minimum-norm lever arm does the same."""
    q = jnp.array([-0.4, 0.2, -0.3])
    pivot, com, m0, delta_eta = jnp.array([0.1, -0.65]), jnp.array([-0.3, -0.45]), 60.0, 5.0
    tip = forward_kinematics(arm, q)
    for force in (jnp.array([0.0, -35.0, 0.0]), jnp.array([3.0, -20.0, 0.0])):
        margin = _margin(arm, q, pivot, m0, com, tip, force)
        d = balancing_displacement(margin, delta_eta, force)
        moved = _margin(arm, q, pivot, m0, com, tip - jnp.array([d, 0.0]), force)
        assert margin < delta_eta and d > 0
        assert abs(float(moved) - delta_eta) < TOL
        # min-norm solution of r x F = c, c the z-moment the load must give (F~ is rank 2)
        assert np.linalg.matrix_rank(np.asarray(skew(force))) == 2
        own = float(jnp.cross(planar_to_3d(tip - pivot), force)[2])
        c = jnp.array([0.0, 0.0, delta_eta - (float(margin) - own)])
        r = min_norm_lever_arm(force, c)
        np.testing.assert_allclose(jnp.cross(r, force), c, atol=TOL)
        at_r = _margin(arm, q, pivot, m0, com, pivot + r[:2], force)
        assert abs(float(at_r) - delta_eta) < TOL


def _trajectory(t):
    """An analytic joint trajectory (absolute angles), smooth in t."""
    return jnp.array([-0.5 + 0.3 * jnp.sin(2.0 * t), 0.2 + 0.4 * t ** 2, -0.1 * jnp.cos(3.0 * t)])


def test_inertial_terms_are_the_rate_of_angular_momentum(arm):
    """Eq 23 summed over the links equals dH/dt of the links' angular momentum about the pivot
    (Newton-Euler), H = sum M_i d_Gi x v_Gi + I_Gi q'_i z, differentiated by autodiff."""
    pivot, t = jnp.array([0.1, -0.65]), 0.37
    inertia = rod_inertia(arm.link_masses, arm.link_lengths)
    coms = lambda s: com_positions(arm, _trajectory(s))  # noqa: E731

    def momentum(s):
        v = jax.jacfwd(coms)(s)
        lever = planar_to_3d(coms(s) - pivot)
        spin = inertial_moment_angular(inertia, jax.jacfwd(_trajectory)(s))
        return jnp.sum(arm.link_masses[:, None] * jnp.cross(lever, planar_to_3d(v)) + spin, 0)

    a_g = jax.jacfwd(jax.jacfwd(coms))(t)
    qdd = jax.jacfwd(jax.jacfwd(_trajectory))(t)
    got = inertial_moment(arm.link_masses, inertia, coms(t), pivot, a_g, jnp.zeros(2), qdd)
    np.testing.assert_allclose(-GRAVITY * got, jax.jacfwd(momentum)(t), atol=1e-10)
    # a uniform base acceleration acts on the arm's total mass at its centre of mass
    a_b = jnp.array([1.5, 0.0])
    lin = jnp.sum(inertial_moment_linear(arm.link_masses, coms(t), pivot, jnp.zeros((3, 2)),
                                         a_b), 0)
    centre = jnp.sum(arm.link_masses[:, None] * coms(t), 0) / jnp.sum(arm.link_masses)
    whole = jnp.sum(arm.link_masses) * jnp.cross(planar_to_3d(centre - pivot), planar_to_3d(a_b))
    np.testing.assert_allclose(lin, whole, atol=1e-12)


def test_finite_differences_converge_at_second_order(arm):
    """The encoders' second difference is the central one at t_{k-1}: error ~ T^2."""
    t = 0.8
    exact_q = jax.jacfwd(jax.jacfwd(_trajectory))(t)
    exact_g = jax.jacfwd(jax.jacfwd(lambda s: com_positions(arm, _trajectory(s))))(t)
    errors = []
    for period in (0.02, 0.01):
        qs = [_trajectory(t + period), _trajectory(t), _trajectory(t - period)]
        gs = [com_positions(arm, q) for q in qs]
        errors.append((float(jnp.max(jnp.abs(second_difference(*qs, period) - exact_q))),
                       float(jnp.max(jnp.abs(second_difference(*gs, period) - exact_g)))))
    for coarse, fine in zip(*errors):
        assert fine < coarse / 3.5  # ~4x per halving of T


@pytest.fixture(scope="module")
def case_runs():
    case, scenario = case_study()
    q0 = initial_posture(case, n_seeds=128)
    return case, scenario, q0, simulate(case, scenario, q0, True), \
        simulate(case, scenario, q0, False)


def test_case_study_adapts_and_baseline_tips(case_runs):
    case, scenario, _, adapted, baseline = case_runs
    a, b = summarize(adapted), summarize(baseline)
    assert not bool(a.tipped) and float(jnp.min(adapted.margin)) >= 0.0
    assert float(a.final_margin) >= float(scenario.delta_eta)  # eq 20 holds again at full load
    assert float(a.travel) > 0 and int(a.solver_failures) == 0
    assert bool(b.tipped) and float(b.travel) == 0.0
    first = int(np.argmax(np.asarray(baseline.margin) < 0))
    assert float(b.tip_time) == pytest.approx(first * case.period)
    assert float(baseline.load[first]) < float(scenario.load_mass)  # tips during the ramp


def test_batch_of_scenarios_equals_single_runs(case_runs):
    case, scenario, q0, _, _ = case_runs
    batch = grid_scenarios(scenario, [25.0, 40.0], [50.0, 70.0])
    got = sweep(case, batch, q0, True)
    for i in range(2 * 2):
        one = jax.tree_util.tree_map(lambda x: x[i], batch)
        want = summarize(simulate(case, one, q0, True))
        for g, w in zip(got, want):
            # equal up to round-off that the loop's 200 Newton updates amplify: vmapped and
            # single programs compile differently (measured: 4e-9 relative at XLA's -O0)
            np.testing.assert_allclose(g[i], w, rtol=1e-7, atol=1e-12)


# ------------------------------------------------------------------ the `coin-jax adapt` command
def _adapt(argv, capsys):
    from coin_jax.cli import main
    code = main(["adapt", *map(str, argv)])
    return code, *capsys.readouterr()


@pytest.mark.parametrize("scenario, fragment", [
    ({"load_mass": 30, "wheels": 4}, "unknown keys ['wheels']"),
    ({"load_mass": -1}, "load_mass: must be non-negative"),
    ({"pivot": [0.1]}, "pivot: expected [x, y] in metres"),
    ({"duration": 0.01}, "duration: needs at least 3 periods"),
    ({"arm": "spatial11"}, "takes a planar arm"),
])
def test_adapt_scenario_errors_name_the_file_and_field(tmp_path, capsys, scenario, fragment):
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(scenario))
    out = tmp_path / "out"
    code, _, err = _adapt(["--scenario", path, "--scenarios", 2, "--out", out], capsys)
    assert code == 2 and err.startswith(f"coin-jax adapt: error: {path}") and fragment in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.slow
def test_adapt_writes_summary_timeseries_and_figures(tmp_path, capsys, case_runs):
    """The case study through the CLI: the same outcome as the library run, every sample in
    timeseries.csv, the figures written."""
    case, scenario, _, adapted, _ = case_runs
    out = tmp_path / "out"
    code, stdout, _ = _adapt(["--scenarios", 4, "--out", out], capsys)
    assert code == 0 and "adaptive" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["adapted"]["tipped_over"] and summary["baseline"]["tipped_over"]
    assert summary["adapted"]["total_displacement_m"] == pytest.approx(
        float(summarize(adapted).travel), abs=1e-9)
    assert summary["sweep"]["scenarios"] == 4
    rows = list(csv.DictReader((out / "timeseries.csv").open()))
    assert len(rows) == case.steps and rows[0].keys() >= {"t", "load", "margin",
                                                           "margin_baseline", "base_x"}
    assert {r["status"] for r in rows} == {"converged"}
    for name in ("adaptive_snapshots.png", "adaptive_timeseries.png", "adaptive_sweep.png"):
        assert (out / name).stat().st_size > 0
