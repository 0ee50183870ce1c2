"""Training along rays (eq 19): branch continuation, family jumps, fits, the table file."""

import os

import numpy as np
import pytest

from coin_jax import PlanarArm, TrainingTable, evaluate_fit, multistart_solve, train
from coin_jax import wrap_angle


def test_samples_are_global_optima_on_their_rays(planar4_table):
    """Spot-check a few samples against an independent multistart with other seeds."""
    t = planar4_table
    for d in (0, 2, 5):
        k = np.arange(3, len(t.radii), 25)
        direction = np.array([np.cos(t.directions[d]), np.sin(t.directions[d])])
        targets = t.radii[k, None] * direction
        ref = multistart_solve(t.arm, targets, n_seeds=1024, seed=11)
        assert np.all(t.eta[d, k] <= ref.eta + 1e-6)


def test_x_axis_history_is_one_continuous_branch_except_at_jumps(planar4_table):
    t = planar4_table
    q = t.q[0]
    steps = np.max(np.abs(np.diff(q, axis=0)), axis=1)
    assert q[0, 0] >= 0  # documented branch choice
    smooth = ~t.jumps[0, 1:]
    # away from jumps neighbouring samples differ by far less than a mirror flip would
    assert np.all(steps[smooth] < 0.2)
    assert np.allclose(q, q[0] + np.unwrap(q - q[0], axis=0))  # no 2 pi wraps inside


def test_the_lambda_jump_is_detected_where_the_multipliers_jump(planar4_table):
    """docs/design.md, fact 2: lam_1 jumps near x = 0.70 m on this arm. The detector must put a
    break at the sample with the largest multiplier change (found from the data here)."""
    t = planar4_table
    dlam = np.abs(np.diff(t.lam[0, :, 0]))
    biggest = int(np.argmax(dlam)) + 1
    assert t.jumps[0, biggest]
    assert dlam.max() > 20 * np.median(dlam)


def test_piecewise_fit_beats_the_single_polynomial(planar4_table):
    report = planar4_table.fit_report()
    assert report["piecewise"]["max_residual_q_rad"] < report["paper"]["max_residual_q_rad"]
    # the piecewise fit reproduces the x-axis samples it was fitted to
    fit0 = planar4_table.axis_fit("piecewise")
    t = planar4_table
    values = np.stack([np.asarray(evaluate_fit(fit0, r)) for r in t.radii])
    err = np.abs(values[:, :t.arm.n] - t.q[0])
    assert np.nanmax(err) <= report["piecewise"]["max_residual_q_rad"] + 1e-12


def test_save_load_round_trip(planar4_table, tmp_path):
    path = tmp_path / "table.npz"
    planar4_table.save(path)
    back = TrainingTable.load(path, planar4_table.arm)
    np.testing.assert_array_equal(back.q, planar4_table.q)
    for field in ("fits", "paper_fit"):
        for a, b in zip(getattr(back, field), getattr(planar4_table, field)):
            np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.arm.link_masses, planar4_table.arm.link_masses)
    assert back.arm.name == planar4_table.arm.name and back.degree == planar4_table.degree


def test_load_rejects_another_arm_and_broken_files(planar4_table, tmp_path):
    path = tmp_path / "table.npz"
    planar4_table.save(path)
    other = PlanarArm.create([0.5, 0.5, 0.4, 0.3], [4, 3, 2, 2], name="heavier")
    with pytest.raises(ValueError, match="trained for arm 'planar4'"):
        TrainingTable.load(path, other)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match=f"{truncated}: not a readable table file, truncated"):
        TrainingTable.load(truncated)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, weights=np.ones(3))
    with pytest.raises(ValueError, match="not a coin_jax table"):
        TrainingTable.load(foreign)
    with pytest.raises(ValueError, match="no such file"):
        TrainingTable.load(tmp_path / "missing.npz")


def test_interrupted_save_keeps_the_previous_table(planar4_table, tmp_path, monkeypatch):
    path = tmp_path / "table.npz"
    planar4_table.save(path)
    before = path.read_bytes()

    def crash(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        planar4_table.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["table.npz"]  # no temporary left behind
    TrainingTable.load(path, planar4_table.arm)


def test_training_argument_errors(planar4_table):
    arm = planar4_table.arm
    for kwargs, field in ((dict(n_samples=1), "samples"), (dict(n_seeds=0), "seeds"),
                          (dict(degree=-1), "degree"), (dict(n_rays=0), "rays")):
        with pytest.raises(ValueError, match=field):
            train(arm, **kwargs)


def test_single_ray_is_the_papers_x_axis():
    arm = PlanarArm.create([0.6, 0.5, 0.4], [5, 3, 2])
    table = train(arm, n_samples=30, n_seeds=128, n_rays=1)
    assert table.directions.tolist() == [0.0]
    assert np.all(np.abs(wrap_angle(table.q[0, :, 0])) <= np.pi)
