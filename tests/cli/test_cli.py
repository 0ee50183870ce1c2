"""The coin-jax command: end to end, and one-line errors with no partial output."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coin_jax.cli import main


@pytest.fixture(scope="module")
def table_file(tmp_path_factory, planar4_table):
    path = tmp_path_factory.mktemp("table") / "planar4.npz"
    planar4_table.save(path)
    return path


def write(path, text):
    path.write_text(text, newline="")
    return path


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_presets_lists_name_kind_joints_description(capsys):
    code, out, _ = run(["presets"], capsys)
    assert code == 0
    rows = [line.split(" ", 3) for line in out.strip().splitlines()]
    assert ["planar4", "planar", "4"] == rows[[r[0] for r in rows].index("planar4")][:3]


def test_solve_writes_every_row_in_order(tmp_path, table_file, capsys):
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.2,0.3\n3.0,0.0\n0.9,-0.2\n")
    out = tmp_path / "out.csv"
    code, stdout, _ = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out", out,
                           "--table", table_file], capsys)
    assert code == 0 and "1 unreachable" in stdout
    rows = list(csv.DictReader(out.open()))
    assert [r["status"] for r in rows] == ["converged", "unreachable", "converged"]
    assert list(rows[0])[:6] == ["px", "py", "status", "iterations", "residual", "eta"]
    assert list(rows[0])[-1] == "theta4"
    q = np.array([float(rows[0][f"q{i}"]) for i in range(1, 5)])
    theta = np.array([float(rows[0][f"theta{i}"]) for i in range(1, 5)])
    np.testing.assert_allclose(np.angle(np.exp(1j * np.cumsum(theta))), np.angle(np.exp(1j * q)),
                               atol=1e-9)
    l = np.array([0.5, 0.5, 0.4, 0.3])
    np.testing.assert_allclose([l @ np.cos(q), l @ np.sin(q)], [1.2, 0.3], atol=1e-9)


def test_chunked_solve_equals_one_batch(tmp_path, table_file, capsys):
    """--chunk 2 on 5 rows pads the last chunk (with NaN rows): the same rows and values come
    out as from one batch."""
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.2,0.3\n3.0,0.0\n0.9,-0.2\n1.0,0.6\n0.4,0.8\n")
    outs = []
    for chunk in (2, 65536):
        out = tmp_path / f"out{chunk}.csv"
        code, stdout, _ = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out", out,
                               "--table", table_file, "--chunk", chunk], capsys)
        assert code == 0 and "solved 5 targets" in stdout and "0 needed" in stdout
        outs.append(list(csv.DictReader(out.open())))
    assert [r["status"] for r in outs[0]] == [r["status"] for r in outs[1]]
    for a, b in zip(*outs):
        np.testing.assert_allclose(float(a["eta"]), float(b["eta"]), atol=1e-12)


@pytest.mark.slow  # 9-15 s of its own compiling: the fast suite keeps about 4 min
def test_train_then_solve_with_paper_method(tmp_path, capsys):
    arm = write(tmp_path / "arm.json", json.dumps(
        {"kind": "planar", "name": "small", "link_lengths": [0.6, 0.5, 0.4],
         "link_masses": [5, 3, 2], "com_offsets": [0.3, 0.25, 0.2]}))
    table = tmp_path / "t.npz"
    code, out, _ = run(["train", "--arm", arm, "--out", table, "--samples", 30, "--seeds", 64],
                       capsys)
    assert code == 0 and table.exists()
    tasks = write(tmp_path / "tasks.csv", "px,py\r\n1.0,0.2\r\n")  # Windows line endings
    code, _, _ = run(["solve", "--arm", arm, "--tasks", tasks, "--out", tmp_path / "o.csv",
                      "--table", table, "--method", "paper"], capsys)
    assert code == 0


@pytest.mark.parametrize("content, fragment", [
    ("", "empty file"),
    ("x,y\n1,2\n", "header must be exactly 'px,py'"),
    ("px,py\n", "no task rows"),
    ("px,py\n1.0,0.2\n0.5\n", "row 2 has 1 columns, expected 2"),
    ("px,py\n1.0,0.2,7\n", "row 1 has 3 columns"),
    ("px,py\n1.0,abc\n", "row 1, column py: not a number: 'abc'"),
    ("px,py\n1.0,0.2\nnan,0.1\n", "row 2, column px: must be finite"),
    ("px,py\n1.0,0.2\n\n0.3,0.1\n", "row 2 is empty"),
    ("px,py,pz\n1,2,3\n", "header must be exactly"),
])
def test_bad_tasks_file_one_line_error_no_output(tmp_path, table_file, capsys, content, fragment):
    tasks = write(tmp_path / "tasks.csv", content)
    out = tmp_path / "out.csv"
    code, stdout, err = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out", out,
                             "--table", table_file], capsys)
    assert code == 2
    assert fragment in err and str(tasks) in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bom_is_accepted(tmp_path, table_file, capsys):
    tasks = tmp_path / "tasks.csv"
    tasks.write_bytes("\ufeffpx,py\n1.0,0.2\n".encode("utf-8"))
    code, _, _ = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out",
                      tmp_path / "o.csv", "--table", table_file], capsys)
    assert code == 0


@pytest.mark.parametrize("arm_json, fragment", [
    ('{"link_lengths": [1, 1, 1], "link_masses": [1, 1]}', "link_masses: expected 3"),
    ('{"link_lengths": [1, -1, 1], "link_masses": [1, 1, 1]}', "link_lengths: must be positive"),
    ('{"link_lengths": [1, 1, 1], "link_masses": [1, 1, 1], "extra": 1}', "unknown keys"),
    ('{"link_lengths": [1, 1, 1]', "invalid JSON"),
    ('[1, 2]', "top level must be a JSON object"),
])
def test_bad_arm_file(tmp_path, capsys, arm_json, fragment):
    arm = write(tmp_path / "arm.json", arm_json)
    out = tmp_path / "t.npz"
    code, _, err = run(["train", "--arm", arm, "--out", out], capsys)
    assert code == 2 and fragment in err and str(arm) in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_table_for_another_arm_and_unknown_preset(tmp_path, table_file, capsys):
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.0,0.2\n")
    code, _, err = run(["solve", "--arm", "planar3", "--tasks", tasks, "--out",
                        tmp_path / "o.csv", "--table", table_file], capsys)
    assert code == 2 and "trained for arm 'planar4'" in err
    code, _, err = run(["solve", "--arm", "planar99", "--tasks", tasks, "--out",
                        tmp_path / "o.csv"], capsys)
    assert code == 2 and "neither a preset" in err


def test_console_script_entry_point(tmp_path):
    """The installed `coin-jax` runs in a fresh process (this is what CI calls)."""
    script = Path(sys.executable).parent / "coin-jax"
    result = subprocess.run([str(script), "presets"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "planar4" in result.stdout


@pytest.mark.slow  # bit for bit: a property of the build users run (tests/conftest.py)
def test_solve_with_devices_matches_the_single_device_path(tmp_path, table_file, capsys):
    """--devices goes through coin_jax.sharding (one device here; 8 in test_sharding.py)."""
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.2,0.3\n3.0,0.0\n0.9,-0.2\n")
    outs = []
    for extra in ([], ["--devices", "1"]):
        out = tmp_path / f"out{len(extra)}.csv"
        code, _, _ = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out", out,
                          "--table", table_file, *extra], capsys)
        assert code == 0
        outs.append(out.read_text())
    assert outs[0] == outs[1]
    code, _, err = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out",
                        tmp_path / "x.csv", "--table", table_file, "--devices", "nine"], capsys)
    assert code == 2 and "--devices" in err


@pytest.mark.slow  # 15-22 s: trains a limited arm (the limits themselves: tests/planar)
def test_arm_with_joint_limits_is_solved_within_them(tmp_path, capsys):
    limits = [[-2.2, 2.2]] * 4
    arm = write(tmp_path / "arm.json", json.dumps(
        {"kind": "planar", "name": "limited", "link_lengths": [0.5, 0.5, 0.4, 0.3],
         "link_masses": [4, 3, 2, 1], "joint_limits": limits}))
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.0,0.3\n0.5,-0.2\n")
    out = tmp_path / "out.csv"
    code, _, _ = run(["solve", "--arm", arm, "--tasks", tasks, "--out", out, "--samples", 24,
                      "--seeds", 48], capsys)
    assert code == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["status"] for r in rows] == ["converged", "converged"]
    theta = np.array([[float(r[f"theta{i}"]) for i in range(1, 5)] for r in rows])
    assert np.all(np.abs(theta) <= 2.2 + 1e-9)
    code, _, err = run(["solve", "--arm", arm, "--tasks", tasks, "--out", out, "--method",
                        "paper", "--samples", 24, "--seeds", 48], capsys)
    assert code == 2 and "--ignore-limits" in err


# ------------------------------------------------------------------ paths the issue list named
def test_solve_method_multistart_reaches_at_least_coins_optimum(tmp_path, table_file, capsys):
    """--method multistart is the global reference itself: on the same rows it converges, meets
    the constraint, and is never worse than COIN by more than the grading tolerance."""
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.2,0.3\n0.9,-0.2\n-0.4,1.1\n")
    outs = {}
    for method in ("coin", "multistart"):
        outs[method] = tmp_path / f"{method}.csv"
        code, stdout, _ = run(["solve", "--arm", "planar4", "--tasks", tasks, "--out",
                               outs[method], "--table", table_file, "--method", method,
                               "--seeds", 256], capsys)
        assert code == 0 and f"with {method}: 3 converged" in stdout
    coin, ms = (list(csv.DictReader(outs[m].open())) for m in ("coin", "multistart"))
    l = np.array([0.5, 0.5, 0.4, 0.3])
    for ours, ref in zip(coin, ms):
        q = np.array([float(ref[f"q{i}"]) for i in range(1, 5)])
        np.testing.assert_allclose([l @ np.cos(q), l @ np.sin(q)],
                                   [float(ref["px"]), float(ref["py"])], atol=1e-9)
        assert float(ref["eta"]) <= float(ours["eta"]) + 1e-6


def test_update_table_remembers_the_fallbacks_answers(tmp_path, planar4_table, capsys):
    """A table whose fits and samples are useless (every warm start the stretched arm:
    singular) needs the fallback on every target; `solve --update-table` stores what it found in the file, and the
    same query then needs no fallback (its extra samples warm-start it)."""
    import dataclasses

    from coin_jax import PolyFit, TrainingTable
    fits = planar4_table.fits
    useless = dataclasses.replace(planar4_table, fits=PolyFit(
        fits.breaks, fits.center, fits.halfwidth, np.zeros_like(fits.coeffs), fits.residual),
        q=np.zeros_like(planar4_table.q))  # the lookup reads the samples themselves
    path = tmp_path / "useless.npz"
    useless.save(path)
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.2,0.3\n-0.4,1.1\n0.6,-0.7\n")
    argv = ["solve", "--table", path, "--tasks", tasks, "--out", tmp_path / "o.csv",
            "--update-table"]
    code, stdout, _ = run(argv, capsys)
    assert code == 0 and "3 converged; 3 needed the multistart fallback, added to" in stdout
    assert len(TrainingTable.load(path).extra_targets) == 3
    code, stdout, _ = run(argv, capsys)
    assert code == 0 and "3 converged; 0 needed the multistart fallback" in stdout


def test_out_csv_keeps_limited_joint_angles_as_solved(tmp_path):
    """A joint limited to [0, 4] rad at 3.5 rad is written as 3.5, not wrapped to -2.78; an
    unlimited joint at 3.5 rad is wrapped."""
    import io

    from coin_jax import PlanarArm, Solution
    from coin_jax.cli.tasks import write_rows
    arm = PlanarArm.create([0.5, 0.5, 0.4, 0.3], [4, 3, 2, 1],
                           joint_limits=[[-np.inf, np.inf], [0.0, 4.0], [-np.inf, np.inf],
                                         [-np.inf, np.inf]])
    theta = np.array([[0.1, 3.5, 3.5, 0.2]])
    sol = Solution(np.cumsum(theta, 1), np.zeros((1, 2)), np.zeros(1), np.zeros(1, int),
                   np.zeros(1, int), np.zeros(1))
    f = io.StringIO()
    write_rows(f, np.zeros((1, 2)), sol, arm)
    written = np.array([float(v) for v in f.getvalue().strip().split(",")[-4:]])
    np.testing.assert_allclose(written, [0.1, 3.5, 3.5 - 2 * np.pi, 0.2], atol=1e-12)


@pytest.mark.slow  # 11-14 s (a training and two solves of their own): a CLI variant
def test_ignore_limits_trains_and_loads_an_unlimited_table(tmp_path, capsys):
    arm = write(tmp_path / "arm.json", json.dumps(
        {"kind": "planar", "name": "limited", "link_lengths": [0.5, 0.5, 0.4, 0.3],
         "link_masses": [4, 3, 2, 1], "joint_limits": [[-2.2, 2.2]] * 4}))
    table = tmp_path / "free.npz"
    code, stdout, _ = run(["train", "--arm", arm, "--ignore-limits", "--samples", 24, "--seeds",
                           48, "--out", table], capsys)
    assert code == 0 and "within its joint limits" not in stdout
    from coin_jax import TrainingTable
    assert not TrainingTable.load(table).arm.has_limits
    tasks = write(tmp_path / "tasks.csv", "px,py\n1.0,0.3\n")
    code, _, err = run(["solve", "--arm", arm, "--table", table, "--tasks", tasks, "--out",
                        tmp_path / "o.csv"], capsys)
    assert code == 2 and "joint_limits differs" in err and not (tmp_path / "o.csv").exists()
    for extra in (["--arm", arm, "--ignore-limits"], []):
        code, _, err = run(["solve", "--table", table, "--tasks", tasks, "--out",
                            tmp_path / "o.csv", *extra], capsys)
        assert code == 0, err


def test_internal_errors_are_not_reported_as_bad_input(monkeypatch, capsys):
    """Only ValueError (bad input) becomes a one-line error with exit 2; anything else (out of
    memory, an XLA failure) surfaces as itself, with its traceback."""
    from coin_jax.cli import presets

    def broken(args):
        raise RuntimeError("XLA failure")
    monkeypatch.setattr(presets, "run", broken)
    with pytest.raises(RuntimeError, match="XLA failure"):
        main(["presets"])
    assert "error:" not in capsys.readouterr().err
