"""Real robots from URDF: flat trailing joints, rounded axes, chains without a COIN centre
(the atlas), and one-line CLI errors on example-robot-data files and edited copies.

Real arms need the optional `robots` extra (the `example_robot` fixture, tests/conftest.py). The atlas's end-to-end test
trains turntable4 (4 joints, its multistart compiled for test_spatial_global already) as an
atlas; the Panda's global rate within its limits is the slow test (bench/urdf_arms.py
measures it on 1,000 targets)."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import Solution, Status, reaches_reference, wrap_angle
from coin_jax import spatial as sp
from coin_jax.cli import main
from coin_jax.core.interior import into_box
from coin_jax.core.solution import MULTISTART_OPTIONS
from coin_jax.spatial import atlas, geometry, urdf
from coin_jax.spatial.training import ATLAS_NEIGHBOURS

EXACT = 1e-12          # m, kg m: a frozen joint at 0 is the robot with that joint at 0
ETA_TOL = 1e-6         # kg m: reaching the reference (as reaches_reference)
REFERENCE_SEEDS = 32   # turntable4: 32 seeds reach the 128-seed optimum on 200/200 targets
                       # (bench/spatial_global.py); seed 1, not training's 0


def _tips_and_etas(chain, q):
    return (np.asarray(jax.vmap(sp.forward_kinematics, (None, 0))(chain, q)),
            np.asarray(jax.vmap(sp.tilting_moment, (None, 0))(chain, q)))


def test_flat_trailing_joint_is_frozen_at_zero_exactly(example_robot):
    ur5 = example_robot("ur5")
    frozen, kept = ur5.load(), ur5.load(flat_joints="keep")
    assert kept.joint_names[:5] == frozen.joint_names and kept.n == 6
    assert kept.joint_names[5] == "wrist_3_joint"  # rolls about tool0, its COM on the axis
    q = np.asarray(sp.random_postures(frozen, jax.random.PRNGKey(0), 8))
    with_zero = np.concatenate([q, np.zeros((8, 1))], 1)
    for ours, robot in zip(_tips_and_etas(frozen, q), _tips_and_etas(kept, with_zero)):
        np.testing.assert_allclose(ours, robot, atol=EXACT)
    assert frozen.total_mass == pytest.approx(kept.total_mass, abs=EXACT)
    # what makes it flat: rolling it moves neither the tip nor eta
    q_roll = with_zero.copy()
    q_roll[:, 5] = 1.0
    for ours, robot in zip(_tips_and_etas(kept, with_zero), _tips_and_etas(kept, q_roll)):
        np.testing.assert_allclose(ours, robot, atol=EXACT)
    assert example_robot("panda").load().n == 7  # the Panda's hand hangs 2 mm off joint 7: not flat
    with pytest.raises(ValueError, match="flat_joints"):
        urdf.EXAMPLE_ROBOTS["ur5"].load(flat_joints="drop")


def test_coin_centre_accepts_rounded_urdf_axes_and_refuses_real_misses(example_robot):
    xarm = example_robot("xarm7").load()  # rpy 1.5708: joint 2's axis is 4e-6 rad off horizontal
    np.testing.assert_allclose(sp.coin_centre(xarm), [0.0, 0.267, 0.0], atol=1e-9)
    with pytest.raises(ValueError, match=r"'arm_2_joint' to meet .*'arm_1_joint'.*0\.125 m"):
        sp.coin_centre(example_robot("tiago").load())
    with pytest.raises(ValueError, match="vertical .*'arm_left_1_joint'"):
        sp.coin_centre(example_robot("tiago_pro").load())  # tilted shoulders
    tilted = dataclasses.replace(xarm, axes=xarm.axes.at[0].set(
        [np.sin(2 * geometry.AXIS_TOL), 0.0, np.cos(2 * geometry.AXIS_TOL)]))
    assert not sp.has_coin_centre(tilted)
    assert [sp.default_kind(c) for c in (xarm, example_robot("tiago").load(), sp.spatial11())] == \
        ["atlas", "atlas", "rays"]  # limits or no centre: atlas; the paper's setting: rays


@pytest.mark.slow  # 9-15 s of its own compiling: the fast suite keeps about 4 min
def test_slightly_tilted_axes_cost_iterations_not_errors():
    """turntable4 with its yaw and pitch axes tilted by half AXIS_TOL (worse than any URDF file
    here) and missing each other by half OFFSET_TOL: the turn about the actual axes lands
    within a few tilts times the reach of the target (exactly on it for straight axes,
    test_spatial_global), and Newton ends where it does for straight axes (measured: the
    same iteration counts, postures 1e-4 rad apart)."""
    straight = sp.spatial_presets()["turntable4"]
    tilt = geometry.AXIS_TOL / 2
    axes = np.asarray(straight.axes).copy()
    axes[0] = [np.sin(tilt), np.cos(tilt), 0.0]
    axes[1] = [0.0, np.sin(tilt), np.cos(tilt)]
    origins = np.asarray(straight.origin_xyz).copy()
    origins[1, 0] += geometry.OFFSET_TOL / 2
    rng = np.random.default_rng(2)
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (8, straight.n)))
    u = rng.normal(size=(8, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    beta, gamma = np.arcsin(u[:, 1]), np.arctan2(u[:, 2], u[:, 0])
    turn = jax.jit(jax.vmap(sp.rotate_posture, (None, None, 0, 0, 0)))
    solve = jax.jit(jax.vmap(sp.newton_solve, (None, 0, 0, 0)))
    lam0 = jax.jit(jax.vmap(sp.multiplier_estimate, (None, 0)))
    results = []
    for chain in (straight, dataclasses.replace(straight, axes=jnp.asarray(axes),
                                                origin_xyz=jnp.asarray(origins))):
        centre = sp.coin_centre(chain)
        tips = np.asarray(jax.vmap(sp.forward_kinematics, (None, 0))(chain, q))
        targets = centre + np.linalg.norm(tips - centre, axis=1, keepdims=True) * u
        start = turn(chain, jnp.asarray(centre), q, beta, gamma)
        miss = np.linalg.norm(np.asarray(jax.vmap(sp.forward_kinematics, (None, 0))(
            chain, start)) - targets, axis=1)
        assert np.all(miss <= 10 * geometry.AXIS_TOL * chain.reach)
        results.append(solve(chain, jnp.asarray(targets), start, lam0(chain, start)))
    exact, tilted = results  # the same KKT points up to the tilt, an iteration apart at most
    np.testing.assert_array_equal(tilted.status, exact.status)
    assert np.all(np.asarray(tilted.status) != Status.MAX_ITER)
    assert np.max(np.abs(tilted.iterations - exact.iterations)) <= 1
    assert np.max(np.abs(np.asarray(wrap_angle(tilted.q - exact.q)))) <= 10 * geometry.AXIS_TOL


def test_neighbour_starts_pick_distinct_postures_nearest_first():
    chain = sp.spatial_presets()["turntable4"]
    samples = jnp.array([[1.0, 0, 0], [1.01, 0, 0], [1.02, 0, 0], [1.2, 0, 0], [3.0, 0, 0]])
    q = jnp.array([[0.0] * 4, [0.1] * 4, [0.0, 0.0, 0.0, 2 * np.pi - 0.1],  # like sample 0
                   [0.0, 1.0, 0.0, 0.0], [3.0] * 4])
    lam = jnp.arange(15.0).reshape(5, 3)
    starts, lams = atlas.neighbour_starts(chain, samples, q, lam, jnp.array([1.0, 0, 0]), 3)
    np.testing.assert_array_equal(starts, q[jnp.array([0, 3, 4])])  # 1 and 2 repeat 0
    np.testing.assert_array_equal(lams, lam[jnp.array([0, 3, 4])])
    # closeness chains in distance order: 2 is like 1, which is like 0, but not like 0 itself;
    # 2 repeats a nearer sample (1), so the next pick is 3
    q = q.at[1].set([0.4] * 4).at[2].set([0.8] * 4)
    starts, _ = atlas.neighbour_starts(chain, samples, q, lam, jnp.array([1.0, 0, 0]), 2)
    np.testing.assert_array_equal(starts, q[jnp.array([0, 3])])


@pytest.mark.parametrize("k", [1, 5, 32, 60])
def test_nearest_first_is_a_full_sort_cut_to_k(k):
    rng = np.random.default_rng(k)
    dist = rng.uniform(size=60)
    dist[10:14] = dist[3]  # exact ties go to the lower index, as a stable sort
    got = jax.jit(atlas.nearest_first, static_argnums=1)(jnp.asarray(dist), k)
    np.testing.assert_array_equal(got, np.argsort(dist, kind="stable")[:k])


def test_seam_hops_turn_a_joint_at_a_limit_back_within_the_limits(example_robot):
    panda = example_robot("panda").load()
    lo, hi = np.asarray(panda.joint_limits).T
    wide = atlas.wide_joints(panda)
    np.testing.assert_array_equal(wide, [0, 1, 2, 4, 5, 6])  # joint 4 spans 3.0 rad < pi
    q = (lo + hi) / 2
    q[0], q[6] = hi[0], lo[6]
    starts, hop = (np.asarray(a) for a in atlas.seam_hops(panda, q))
    np.testing.assert_array_equal(hop, [True, False, False, False, False, True])
    np.testing.assert_allclose(starts[0], np.where(np.arange(7) == 0, lo[0], q))
    np.testing.assert_allclose(starts[5], np.where(np.arange(7) == 6, hi[6], q))
    np.testing.assert_allclose(starts[1], q)
    ur5 = example_robot("ur5").load()  # +-2 pi: a turn back is the same angle, away from the limit
    q = np.zeros(ur5.n)
    q[0] = 2 * np.pi
    starts, hop = (np.asarray(a) for a in atlas.seam_hops(ur5, q))
    assert hop[0] and not hop[1:].any()
    np.testing.assert_allclose(starts[0], np.zeros(ur5.n), atol=1e-15)


def test_starts_inside_limits_wider_than_a_turn_stay_put():
    """UR and xArm joints span +-2 pi: a start inside them (a trained optimum, a seam hop) is
    its own nearest representative; it was moved a turn down, next to the lower limit."""
    lo, hi = np.full(4, -2 * np.pi), np.full(4, 2 * np.pi)
    theta = np.array([0.0, 1.0, 6.0, -6.0])
    np.testing.assert_array_equal(into_box(jnp.asarray(theta), lo, hi, 0.01), theta)
    np.testing.assert_allclose(into_box(jnp.asarray([7.0]), lo[:1], hi[:1], 0.01),
                               [7.0 - 2 * np.pi * 2], atol=1e-12)  # outside: into [lo, lo + 2 pi)


@pytest.fixture(scope="module")
def turntable_atlas():
    return sp.train(sp.spatial_presets()["turntable4"], kind="atlas", n_samples=48, n_seeds=16)


@pytest.mark.slow
def test_atlas_trains_solves_and_saves(turntable_atlas, tmp_path):
    table = turntable_atlas
    chain = table.arm
    assert table.kind == "atlas" and len(table.directions) == 0 and len(table.atlas_eta) == 48
    assert "atlas of 48" in table.describe()
    targets = atlas.sample_targets(chain, 24, seed=5)  # other postures than training's
    ref = sp.multistart_solve(chain, targets, n_seeds=REFERENCE_SEEDS, seed=1)
    found = np.asarray(ref.status) == Status.CONVERGED
    sol = sp.coin_solve(table, targets)
    assert found.all() and np.all(reaches_reference(sol, ref, ETA_TOL))
    tips = jax.vmap(sp.forward_kinematics, (None, 0))(chain, jnp.asarray(sol.q))
    np.testing.assert_allclose(tips, targets, atol=1e-9)
    path = tmp_path / "atlas.npz"
    table.save(path)
    loaded = sp.SpatialTable.load(path, chain)
    assert loaded.kind == "atlas"
    np.testing.assert_array_equal(loaded.atlas_q, table.atlas_q)
    with pytest.raises(ValueError, match="method paper"):
        sp.coin_solve(table, targets, method="paper")
    dataclasses.replace(table, kind="rays").save(path)
    with pytest.raises(ValueError, match="a rays table needs its own samples"):
        sp.SpatialTable.load(path)


@pytest.mark.slow
def test_neighbour_rounds_recover_a_sample_the_multistart_missed(turntable_atlas):
    """A sample marked unsolved (its posture scrambled) gets its optimum from its neighbours."""
    table = turntable_atlas
    targets = table.atlas_targets
    sol = Solution(table.atlas_q.copy(), table.atlas_lam.copy(), table.atlas_eta.copy(),
                      np.zeros(len(targets), int), np.zeros(len(targets), int),
                      np.zeros(len(targets)))
    sol.q[0], sol.status[0] = 3.0, Status.MAX_ITER
    fixed = atlas.refine(table.arm, targets, sol, ATLAS_NEIGHBOURS, MULTISTART_OPTIONS,
                         sp.lateral_axis())
    assert fixed.status[0] == Status.CONVERGED
    assert fixed.eta[0] == pytest.approx(table.atlas_eta[0], abs=ETA_TOL)


# ----------------------------------------------------------------------- CLI errors
def _edit(text, pattern, new):
    edited, count = re.subn(pattern, new, text, count=1, flags=re.S)
    assert count == 1, pattern
    return edited


EDITS = {  # an edited copy of panda.urdf -> the error its import must name
    "floating": (r'(<joint name="panda_joint3") type="revolute"', r'\1 type="floating"',
                 "joint 'panda_joint3'.*floating"),
    "mimic": (r'(<joint name="panda_joint2".*?)</joint>',
              r'\1<mimic joint="panda_joint1"/></joint>', "joint 'panda_joint2'.*mimic"),
    "no_mass": (r'(<link name="panda_link3">.*?)<mass value="[^"]*"/>', r"\1",
                "link 'panda_link3'.*no <mass>"),
}


@pytest.mark.parametrize("case", [*EDITS, "all_inertials"])
def test_cli_names_the_joint_or_link_of_an_edited_panda(case, example_robot, tmp_path, capsys):
    text = example_robot("panda").path().read_text()
    if case == "all_inertials":
        text, message = re.sub(r"<inertial>.*?</inertial>", "", text, flags=re.S), \
            "no <inertial> mass on the moving links"
    else:
        pattern, new, message = EDITS[case]
        text = _edit(text, pattern, new)
    path = tmp_path / "panda.urdf"
    path.write_text(text)
    _expect_error(["train", "--arm", path, "--tip", "panda_hand_tcp"], f"{path}: .*{message}",
                  tmp_path, capsys)


@pytest.mark.parametrize("robot, extra, message", [
    ("panda", ["--tip", "nope"], "tip link 'nope' is not in the URDF"),
    ("panda", ["--tip", "panda_link2", "--base", "panda_link5"],
     "tip link 'panda_link2' does not descend from base link 'panda_link5'"),
    ("tiago", ["--tip", "arm_tool_link"], "joint 'torso_lift_joint': prismatic"),
])
def test_cli_errors_on_real_urdf_files(robot, extra, message, example_robot, tmp_path, capsys):
    path = example_robot(robot).path()
    _expect_error(["train", "--arm", path, *extra], f"{re.escape(str(path))}: {message}",
                  tmp_path, capsys)


def _expect_error(argv, message, tmp_path, capsys):
    out = tmp_path / "table.npz"
    assert main([str(a) for a in [*argv, "--out", out]]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    assert not out.exists()


@pytest.mark.slow
def test_panda_atlas_is_global_within_its_limits(panda):
    """Default training (about 3 minutes here), 100 random reachable targets, an independent
    256-seed reference (bench/urdf_arms.py: 1,000 targets against 512 seeds)."""
    table = sp.train(panda)
    assert table.kind == "atlas"
    targets = atlas.sample_targets(panda, 100, seed=7)
    ref = sp.multistart_solve(panda, targets, n_seeds=256, seed=1)
    found = np.asarray(ref.status) == Status.CONVERGED
    sol, _ = sp.solve_with_fallback(table, targets)
    assert reaches_reference(sol, ref, ETA_TOL, where=found)[found].mean() >= 0.98
