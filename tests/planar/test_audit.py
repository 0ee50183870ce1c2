"""The eq 17-18 audit: exact Hessians, the reduced-Hessian test, the workspace fractions."""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import (PlanarArm, coin_solve, forward_kinematics, lagrangian,
                      lagrangian_derivatives, moment_coefficients, multistart_solve,
                      reaches_reference, reduced_hessian_is_pd, tilting_moment)
from coin_jax.planar.audit import (FRACTION_KEYS, audit_maps, audit_point, audit_report, audit_tasks,
                            eq17_decomposition, front_domain_mask, lagrangian_hessian,
                            workspace_audit, workspace_grid)
from coin_jax.cli.audit import add_parser as add_audit_parser, run_audit
from coin_jax import wrap_angle
from coin_jax import evaluate_fit

AD_RTOL = 1e-12       # forward- vs reverse-mode autodiff: the same arithmetic, reordered
FD_ATOL = 1e-5        # central second differences of L with step FD_STEP: O(h^2) + eps/h^2
FD_STEP = 1e-4
EQ17_RTOL = 1e-13     # eq 17 is a trigonometric identity: residual / max|H0*| at round-off
STATIONARY_ATOL = 1e-8  # H_S = diag(grad L) at a converged training optimum (tol 1e-10)
CHART_STEP = 1e-3     # finite differences of eta on a chart of the self-motion manifold


def random_arm(rng, n):
    lengths = rng.uniform(0.1, 0.8, n)
    return PlanarArm.create(lengths, rng.uniform(0.5, 5.0, n), rng.uniform(0.0, 1.0, n) * lengths)


def random_points(rng, arm, count):
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (count, arm.n)))
    return q, jnp.asarray(rng.normal(0.0, 10.0, (count, 2)))


ARM_CASES = [(seed, n) for seed, n in enumerate((3, 4, 7))]


@pytest.mark.parametrize("seed,n", ARM_CASES)
def test_hessian_matches_jacrev_finite_differences_and_closed_form(seed, n):
    rng = np.random.default_rng(seed)
    arm = random_arm(rng, n)
    q, lam = (x[0] for x in random_points(rng, arm, 1))
    target = jnp.asarray(rng.normal(0.0, 0.5, 2))
    hess = jax.jit(lagrangian_hessian)(arm, q, lam)

    rev = jax.jacrev(jax.grad(lagrangian, argnums=1), argnums=1)(arm, q, lam, target)
    np.testing.assert_allclose(hess, rev, rtol=AD_RTOL, atol=AD_RTOL * np.abs(rev).max())

    def lag(dq):
        return float(lagrangian(arm, q + dq, lam, target))
    e = np.eye(n) * FD_STEP
    fd = np.array([[(lag(e[i] + e[j]) - lag(e[i] - e[j]) - lag(e[j] - e[i]) + lag(-e[i] - e[j]))
                    / (4 * FD_STEP ** 2) for j in range(n)] for i in range(n)])
    np.testing.assert_allclose(hess, fd, atol=FD_ATOL)

    # absolute angles: the Hessian of L is diagonal (docs/design.md, fact 6) with the solver's entries
    _, diag = lagrangian_derivatives(arm, jnp.cos(q), jnp.sin(q), lam)
    np.testing.assert_allclose(hess, np.diag(diag), rtol=AD_RTOL, atol=AD_RTOL * np.abs(diag).max())


@pytest.mark.parametrize("seed,n", ARM_CASES)
def test_reduced_hessian_test_agrees_with_the_solvers_inertia_test(seed, n):
    rng = np.random.default_rng(100 + seed)
    arm = random_arm(rng, n)
    q, lam = random_points(rng, arm, 400)
    audit = jax.jit(jax.vmap(audit_point, (None, 0, 0)))(arm, q, lam)
    expected = np.asarray(reduced_hessian_is_pd(arm, q, lam))
    assert 0 < expected.sum() < expected.size, "the sample must hold both kinds of point"
    np.testing.assert_array_equal(np.asarray(audit.reduced_pd), expected)
    # Z^T H Z > 0  <=>  KKT inertia (n, m, 0)
    strict_min_inertia = np.all(np.asarray(audit.kkt_inertia) == [n, 2, 0], -1)
    np.testing.assert_array_equal(strict_min_inertia, expected)
    # the full Hessian being PD implies the reduced one is
    assert np.all(expected[np.asarray(audit.full_pd)])


@pytest.mark.parametrize("seed,n", ARM_CASES)
def test_eq17_residual_is_round_off_and_hs_is_the_gradient(seed, n):
    rng = np.random.default_rng(200 + seed)
    arm = random_arm(rng, n)
    q_star, lam_star = random_points(rng, arm, 64)
    beta = jnp.asarray(rng.uniform(-np.pi, np.pi, 64))
    eq17 = jax.jit(jax.vmap(eq17_decomposition, (None, 0, 0, 0)))(arm, q_star, lam_star, beta)
    scale = np.abs(np.asarray(eq17.h0)).max()
    assert np.asarray(eq17.residual).max() <= EQ17_RTOL * scale
    # eq 18 made concrete: H_S = diag(grad_q L(q*, lam*))
    grad, _ = lagrangian_derivatives(arm, jnp.cos(q_star), jnp.sin(q_star), lam_star)
    np.testing.assert_allclose(eq17.hs, jax.vmap(jnp.diag)(grad), atol=EQ17_RTOL * scale)


def test_hs_vanishes_at_a_training_optimum(planar4):
    """At a KKT point on the axis H_S = 0, so eq 17 reduces to H0* cos(beta) > 0."""
    sol = multistart_solve(planar4, np.array([[1.2, 0.0]]), n_seeds=256)
    eq17 = eq17_decomposition(planar4, jnp.asarray(sol.q[0]), jnp.asarray(sol.lam[0]),
                              jnp.asarray(0.7))
    assert np.abs(np.asarray(eq17.hs)).max() <= STATIONARY_ATOL
    np.testing.assert_allclose(eq17.rotated, eq17.h0 * np.cos(0.7), atol=STATIONARY_ATOL)


# ----------------------------------------------------------------------------- saddle vs minimum
def kkt_point(arm, lam, flipped):
    """An exact KKT point for multipliers lam: every dL/dq_i = 0 puts q_i on the direction
    phi_i = atan2(lam_2 l_i, A_i + lam_1 l_i) or opposite it (flipped: d2L/dq_i2 > 0); the
    target is wherever that posture's tip lies."""
    a, l = np.asarray(moment_coefficients(arm)), np.asarray(arm.link_lengths)
    q = np.arctan2(lam[1] * l, a + lam[0] * l) + np.pi * np.asarray(flipped)
    return jnp.asarray(q), jnp.asarray(lam), forward_kinematics(arm, jnp.asarray(q))


def chart_hessian(arm, q, target, closing=(2, 3)):
    """Hessian of eta on the 4-link self-motion manifold in the chart of the two free link
    angles, the `closing` pair reaching the target by two-link IK on q's elbow branch: no
    Lagrangian, multipliers or null space involved."""
    l, q = np.asarray(arm.link_lengths), np.asarray(q)
    a, b = closing
    free = [i for i in range(4) if i not in closing]
    def posture(angles):
        p = np.empty(4)
        p[free] = angles
        w = np.asarray(target) - l[free] @ np.stack([np.cos(angles), np.sin(angles)], -1)
        dist = np.linalg.norm(w)
        alpha = np.arccos((l[a] ** 2 + dist ** 2 - l[b] ** 2) / (2 * l[a] * dist))
        return p, w, np.arctan2(w[1], w[0]), alpha
    _, _, base, _ = posture(q[free])
    elbow = np.sign(wrap_angle(q[a] - base))
    def eta(angles):
        p, w, base, alpha = posture(angles)
        p[a] = base + elbow * alpha
        rest = w - l[a] * np.array([np.cos(p[a]), np.sin(p[a])])
        p[b] = np.arctan2(rest[1], rest[0])
        return float(tilting_moment(arm, jnp.asarray(p)))
    x, e = q[free], np.eye(2) * CHART_STEP
    return np.array([[(eta(x + e[i] + e[j]) - eta(x + e[i] - e[j]) - eta(x - e[i] + e[j])
                       + eta(x - e[i] - e[j])) / (4 * CHART_STEP ** 2) for j in range(2)]
                     for i in range(2)])


def test_reduced_hessian_rejects_a_saddle(planar4):
    q, lam, target = kkt_point(planar4, np.array([1.0, -1.0]), [1, 1, 0, 0])
    chart = np.linalg.eigvalsh(chart_hessian(planar4, q, target))
    assert chart[0] < 0 < chart[1], "the constructed KKT point must be a saddle of eta"
    point = audit_point(planar4, q, lam)
    assert not point.reduced_pd and not point.full_pd
    eigs = np.asarray(point.reduced_eigs)
    assert eigs[0] < 0 < eigs[1]
    assert np.asarray(point.kkt_inertia).tolist() == [3, 3, 0]


def test_reduced_hessian_accepts_known_minima(planar4):
    # every link opposite phi_i: H = diag(d) > 0, a strict minimum by construction
    q, lam, _ = kkt_point(planar4, np.array([-2.0, 1.5]), [1, 1, 1, 1])
    point = audit_point(planar4, q, lam)
    assert point.full_pd and point.reduced_pd
    # the global optimum of a front-domain task: a minimum whose full Hessian is indefinite
    # (links 3-4 lie stretched there, so links 1-2 close the chart)
    target = np.array([0.6, 0.3])
    sol = multistart_solve(planar4, target[None], n_seeds=256)
    assert np.all(np.linalg.eigvalsh(chart_hessian(planar4, sol.q[0], target, (0, 1))) > 0)
    point = audit_point(planar4, jnp.asarray(sol.q[0]), jnp.asarray(sol.lam[0]))
    assert point.reduced_pd and not point.full_pd
    assert np.asarray(point.kkt_inertia).tolist() == [4, 2, 0]


# ----------------------------------------------------------------------------- workspace map
@pytest.fixture(scope="module")
def tiny_audit(planar4_table):
    radii, betas = workspace_grid(planar4_table, 2, 6)
    return workspace_audit(planar4_table, radii, betas, n_seeds=256)


def test_workspace_grid_covers_the_trained_annulus(planar4_table):
    radii, betas = workspace_grid(planar4_table, 24, 72)
    assert planar4_table.radii[0] < radii.min() and radii.max() < planar4_table.radii[-1]
    assert betas.min() > -180 and betas.max() == 180 and 0 in betas
    assert front_domain_mask(betas).sum() == 19  # -20, -15, ..., 70


def test_report_fractions_are_computed(tiny_audit):
    report = json.loads(json.dumps(audit_report(tiny_audit)))  # JSON-serialisable
    assert set(report["fractions"]) == {*FRACTION_KEYS, "eq17_max_residual"}
    assert len(report["grid"]["radii"]) == 2 and len(report["grid"]["betas_deg"]) == 6
    arm, q, lam = tiny_audit.table.arm, tiny_audit.optimum.q, tiny_audit.optimum.lam
    # full Hessian PD at the optimum, recomputed from the closed-form diagonal
    _, d = lagrangian_derivatives(arm, np.cos(q), np.sin(q), lam)
    assert report["fractions"]["full_hessian_pd_at_optimum"] == np.mean(np.all(d > 0, -1))
    # default mode, re-solved independently
    coin = coin_solve(tiny_audit.table, tiny_audit.targets.reshape(-1, 2))
    optimum = jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:]), tiny_audit.optimum)
    assert report["fractions"]["default_mode_global"] == np.mean(reaches_reference(coin, optimum))
    # regions partition the grid: the whole-grid fraction is their cell-weighted mean
    front, rest = report["regions"]["front"], report["regions"]["rest"]
    assert front["cells"] + rest["cells"] == 12
    for key in FRACTION_KEYS:
        mean = (front["fractions"][key] * front["cells"] + rest["fractions"][key] * rest["cells"])
        assert mean / 12 == pytest.approx(report["fractions"][key])


def test_batched_audit_matches_single_task(tiny_audit):
    table, opt = tiny_audit.table, tiny_audit.optimum
    i, j = 1, 2
    s = np.asarray(evaluate_fit(table.axis_fit(), tiny_audit.radii[i]))
    beta = np.deg2rad(tiny_audit.betas_deg[j])
    one = audit_tasks(table.arm, jnp.asarray(s[None, :4]), jnp.asarray(s[None, 4:]),
                      jnp.asarray([beta]), jnp.asarray(opt.q[i, j][None]),
                      jnp.asarray(opt.lam[i, j][None]))
    np.testing.assert_allclose(one.warm_start.hessian_eigs[0],
                               tiny_audit.audit.warm_start.hessian_eigs[i, j], rtol=1e-12)
    assert bool(one.optimum.reduced_pd[0]) == bool(audit_maps(tiny_audit)[
        "reduced_hessian_pd_at_optimum"][i, j])


# ----------------------------------------------------------------------------- command line
def test_cli_writes_report_and_heatmaps(planar4_table, tmp_path):
    table_path = tmp_path / "table.npz"
    planar4_table.save(table_path)
    parser = argparse.ArgumentParser()
    add_audit_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["audit", "--arm", "planar4", "--table", str(table_path),
                              "--grid", "2", "6", "--seeds", "256", "--out", str(tmp_path / "a")])
    assert args.grid == [2, 6]
    args.func(args)
    report = json.loads((tmp_path / "a" / "report.json").read_text())
    assert report["arm"]["name"] == "planar4" and len(report["worst"]) == 6
    assert all({"px", "py", "what"} <= set(w) for w in report["worst"])
    for png in ("audit_conditions.png", "audit_eigenvalues.png"):
        assert (tmp_path / "a" / png).stat().st_size > 0


def test_cli_bad_input_names_the_field(planar4_table, tmp_path):
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")
    with pytest.raises(ValueError, match="--out"):
        run_audit("planar4", None, (2, 4), not_a_dir, progress=False)
    with pytest.raises(ValueError, match="missing.npz"):
        run_audit("planar4", str(tmp_path / "missing.npz"), (2, 4), tmp_path / "o",
                  progress=False)
    with pytest.raises(ValueError, match="--arm"):
        run_audit("no-such-arm", None, (2, 4), tmp_path / "o", progress=False)
    with pytest.raises(ValueError, match="--grid"):
        workspace_grid(planar4_table, 0, 4)
