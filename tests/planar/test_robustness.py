"""Hardening: edge-case targets and arms, and fuzzed file parsers."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from coin_jax import (PlanarArm, Status, TrainingTable, arm_from_dict, coin_solve, constraint,
                      load_arm, train)
from coin_jax.cli.tasks import read_tasks

CONSTRAINT_TOL = 1e-9


def check_solution(arm, targets, sol):
    """The invariants every solve must keep, whatever the input."""
    status = np.asarray(sol.status)
    assert set(status.tolist()) <= {int(s) for s in Status}
    ok = status == Status.CONVERGED
    q = np.asarray(sol.q)
    assert np.all(np.isfinite(q[ok])) and np.all(np.isfinite(np.asarray(sol.eta)[ok]))
    h = np.abs(np.asarray(constraint(arm, q, targets))).max(-1)
    assert np.all(h[ok] <= CONSTRAINT_TOL)
    return status


def test_edge_case_targets_get_defined_statuses(planar4_table):
    arm = planar4_table.arm
    reach = arm.reach
    targets = np.array([
        [reach, 0.0],                  # outer boundary: fully stretched, singular Jacobian
        [0.0, -reach],                 # outer boundary, straight down
        [reach * (1 + 1e-9), 0.0],     # just outside
        [0.0, 0.0],                    # the origin (inner boundary of this arm: r_min = 0)
        [1.0, 0.0],                    # exactly on the training axis
        [-1.0, 0.0],                   # beta = 180 deg
        [-1.0, -1e-300],               # beta = -180 deg (angle wrap)
        [np.nan, 0.5], [np.inf, 0.0], [1e300, 0.0], [-1e300, 1e300],
    ])
    status = check_solution(arm, targets, coin_solve(planar4_table, targets))
    assert status[2] == Status.UNREACHABLE
    assert status[4] == status[5] == status[6] == Status.CONVERGED
    assert status[7] == status[8] == Status.NONFINITE
    assert status[9] == status[10] == Status.UNREACHABLE
    assert status[0] in (Status.SINGULAR, Status.CONVERGED, Status.MAX_ITER)


@pytest.mark.slow  # 11-17 s of its own arm's training and compiles
def test_inner_boundary_of_an_arm_with_a_hole():
    arm = PlanarArm.create([1.0, 0.3, 0.2], [2.0, 1.0, 1.0])  # r_min = 0.5 m
    table = train(arm, n_samples=40, n_seeds=128, n_rays=3)
    targets = np.array([[0.5, 0.0], [0.0, 0.5], [0.4, 0.0], [0.55, 0.1]])
    status = check_solution(arm, targets, coin_solve(table, targets, n_candidates=2))
    assert status[2] == Status.UNREACHABLE
    assert status[3] == Status.CONVERGED


@pytest.mark.parametrize("lengths, masses, coms", [
    pytest.param(np.full(30, 0.05), np.linspace(0.1, 1.0, 30), None,  # 30 links
                 marks=pytest.mark.slow),
    ([0.5, 0.4, 0.3], [1e3, 1e-6, 1.0], None),                         # mass ratio 1e9
    pytest.param([0.5, 0.4, 0.3, 0.2], [2.0, 0.0, 0.0, 1.0], None,     # zero-mass links
                 marks=pytest.mark.slow),
    ([0.5, 0.4, 0.3], [2.0, 1.0, 1.0], [0.0, 0.4, 0.0]),               # COM at joints
    ([0.8, 0.01, 0.7, 0.02], [2.0, 0.1, 1.0, 0.1], None),              # very short links
])
def test_awkward_arms_keep_the_invariants(lengths, masses, coms):
    arm = PlanarArm.create(lengths, masses, coms)
    table = train(arm, n_samples=24, n_seeds=64, n_rays=3)
    rng = np.random.default_rng(0)
    r = rng.uniform(arm.inner_reach, arm.reach, 32)
    b = rng.uniform(-np.pi, np.pi, 32)
    targets = np.stack([r * np.cos(b), r * np.sin(b)], -1)
    status = check_solution(arm, targets, coin_solve(table, targets, n_candidates=2))
    # measured: 32 / 32 converged on every one of these arms (2026-12-16)
    assert np.mean(status == Status.CONVERGED) >= 31 / 32


FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(st.one_of(st.binary(max_size=200),
                 st.text(alphabet="px,y0123456789.-+eE naif\r\n\t\ufeff", max_size=120)
                 .map(lambda t: t.encode("utf-8"))))
def test_fuzzed_task_files_parse_or_fail_with_one_line(tmp_path, data):
    path = tmp_path / "tasks.csv"
    path.write_bytes(data)
    try:
        targets = read_tasks(path)
    except ValueError as exc:
        message = str(exc)
        assert message.startswith(str(path)) and "\n" not in message
    else:
        assert targets.ndim == 2 and targets.shape[1] == 2 and np.all(np.isfinite(targets))


json_values = st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
                           lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
                           max_leaves=12)
arm_keys = st.sampled_from(["kind", "name", "link_lengths", "link_masses", "com_offsets",
                            "joint_limits", "base"])


@FUZZ
@given(st.dictionaries(arm_keys, json_values, max_size=7))
def test_fuzzed_arm_dicts_build_or_fail_with_a_value_error(d):
    try:
        arm = arm_from_dict(d, "ARM.json")
    except ValueError as exc:
        assert str(exc).startswith("ARM.json: ") and "\n" not in str(exc)
    else:
        assert arm.n >= 3


@FUZZ
@given(st.binary(max_size=300))
def test_fuzzed_arm_and_table_files_fail_cleanly(tmp_path, data):
    path = tmp_path / "file"
    path.write_bytes(data)
    for loader in (load_arm, TrainingTable.load):
        try:
            loader(path)
        except ValueError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc)


def test_arm_json_with_wrong_types(tmp_path):
    for doc, fragment in ((
            {"link_lengths": "1,2,3", "link_masses": [1, 1, 1]}, "link_lengths"),
            ({"link_lengths": [1, 1, 1], "link_masses": [1, 1, 1], "name": 7}, "name"),
            ({"link_lengths": [[1], [1], [1]], "link_masses": [1, 1, 1]}, "link_lengths"),
            ({"link_lengths": [1, 1, 1], "link_masses": [1, 1, 1], "base": {"mass": "x"}}, "base")):
        path = tmp_path / "arm.json"
        path.write_text(json.dumps(doc))
        with pytest.raises(ValueError, match=fragment):
            load_arm(path)


@pytest.mark.slow  # bit for bit: a property of the build users run (tests/conftest.py)
@settings(max_examples=4, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 31 - 1), split=st.sampled_from([3, 11]))  # two shapes: two compiles
def test_results_do_not_depend_on_batch_size_or_neighbours(planar4_table, seed, split):
    """Any sub-batch, and the same targets beside NaN/unreachable neighbours, give bitwise
    the same answers as the whole batch (failure is per task, never contagious)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.05, 1.7, 16)
    b = rng.uniform(-np.pi, np.pi, 16)
    targets = np.stack([r * np.cos(b), r * np.sin(b)], -1)
    whole = coin_solve(planar4_table, targets)
    part = coin_solve(planar4_table, targets[:split])
    noisy = coin_solve(planar4_table, np.concatenate([[[np.nan, 0.0], [9.0, 9.0]], targets]))
    for other, offset in ((part, 0), (noisy, 2)):
        count = split if other is part else 16
        for a, b_ in zip(whole, other):
            np.testing.assert_array_equal(np.asarray(a)[:count], np.asarray(b_)[offset:offset + count])
