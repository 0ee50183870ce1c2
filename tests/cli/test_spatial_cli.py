"""The coin-jax command with spatial arms: train -> solve round trips for a preset and
a URDF, the spatial table file, `track --table` with its animation, and one-line errors that
leave no output behind.

Kept fast: one small turntable4 table (8 samples x 8 seeds per ray), trained once, and a URDF
of the same arm whose robot and joint names are turntable4's, so that the jitted solvers
compiled for the preset serve it too (names are static in a `SpatialChain`)."""

import csv
import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import spatial as sp
from coin_jax.cli import main
from coin_jax.core.table_file import FORMAT_VERSION, table_class

TRAINING = ["--samples", 8, "--seeds", 8]
TASKS = "px,py,pz\n0.8,0.5,0.3\n0.5,0.2,-0.4\n5,0,0\n0.3,0.9,0.0\n"  # the third is unreachable

# turntable4 (a yaw turntable under planar3) in URDF form: z-up, so coin_jax's lateral pitch
# axis z is the URDF's -y; zero inertias, as the preset's
ZERO = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
URDF = f"""<robot name="turntable4">
  <link name="base"/>
  <link name="turntable"><inertial><mass value="2"/>{ZERO}</inertial></link>
  <link name="l1"><inertial><origin xyz="0.3 0 0"/><mass value="5"/>{ZERO}</inertial></link>
  <link name="l2"><inertial><origin xyz="0.25 0 0"/><mass value="3"/>{ZERO}</inertial></link>
  <link name="l3"><inertial><origin xyz="0.2 0 0"/><mass value="2"/>{ZERO}</inertial></link>
  <link name="tool"/>
  <joint name="joint1" type="continuous"><parent link="base"/><child link="turntable"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="joint2" type="continuous"><parent link="turntable"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 -1 0"/></joint>
  <joint name="joint3" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.6 0 0"/><axis xyz="0 -1 0"/></joint>
  <joint name="joint4" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 -1 0"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/>
    <origin xyz="0.4 0 0"/></joint>
</robot>"""


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def cli(argv):
    """main() in a module fixture (no capsys there): the exit code must be 0."""
    assert main([str(a) for a in argv]) == 0


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("spatial_cli")


@pytest.fixture(scope="module")
def tasks(work):
    path = work / "tasks.csv"
    path.write_text(TASKS)
    return path


@pytest.fixture(scope="module")
def table(work):
    path = work / "turntable4.npz"
    cli(["train", "--arm", "turntable4", *TRAINING, "--out", path])
    return path


@pytest.fixture(scope="module")
def solved(work, table, tasks):
    out = work / "out.csv"
    cli(["solve", "--table", table, "--tasks", tasks, "--out", out])
    return list(csv.DictReader(out.open()))


@pytest.fixture(scope="module")
def urdf_file(work):
    path = work / "turntable4.urdf"
    path.write_text(URDF)
    return path


def _q(row, n=4):
    return np.array([float(row[f"q{i + 1}"]) for i in range(n)])


def _check_constraint(chain, rows):
    """Converged rows reach their target: FK of the written q (independent of the solver)."""
    for row in rows:
        if row["status"] == "converged":
            target = [float(row[c]) for c in ("px", "py", "pz")]
            tip = np.asarray(sp.forward_kinematics(chain, _q(row, chain.n)))
            np.testing.assert_allclose(tip, target, atol=1e-9)


def test_train_then_solve_round_trip(table, solved):
    assert table_class(table) is sp.SpatialTable
    assert list(solved[0]) == ["px", "py", "pz", "status", "iterations", "residual", "eta",
                               "q1", "q2", "q3", "q4"]
    assert [r["status"] for r in solved] == ["converged", "converged", "unreachable",
                                             "converged"]
    chain = sp.spatial_presets()["turntable4"]
    _check_constraint(chain, solved)
    for row in solved[:2]:
        eta = float(sp.tilting_moment(chain, _q(row)))
        assert float(row["eta"]) == pytest.approx(eta, abs=1e-9)


@pytest.mark.slow  # 9-15 s of its own compiling: the fast suite keeps about 4 min
def test_solve_with_devices_writes_the_single_device_answers(work, table, tasks, solved):
    """--devices shards the COIN pass (`spatial.coin_solve_sharded`; one device here, two in
    tests/spatial/test_spatial_sharding.py); the fallback and the file are the same."""
    out = work / "sharded.csv"
    cli(["solve", "--table", table, "--tasks", tasks, "--out", out, "--devices", "all"])
    assert list(csv.DictReader(out.open())) == solved


def test_solve_prints_summary_and_checks_arm(work, table, tasks, capsys):
    out = work / "checked.csv"
    code, stdout, _ = run(["solve", "--arm", "turntable4", "--table", table, "--tasks", tasks,
                           "--out", out], capsys)
    assert code == 0
    assert "solved 4 targets with coin: 3 converged, 1 unreachable" in stdout


def _same(a, b):
    """Recursive equality of saved values: same types, arrays bit for bit."""
    assert type(a) is type(b)
    if dataclasses.is_dataclass(a) or isinstance(a, tuple) and hasattr(a, "_fields"):
        names = a._fields if isinstance(a, tuple) else [f.name for f in dataclasses.fields(a)]
        for name in names:
            _same(getattr(a, name), getattr(b, name))
    elif isinstance(a, (np.ndarray, jax.Array)):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    else:
        assert a == b


def test_save_load_round_trip_is_exact(work, table):
    loaded = sp.SpatialTable.load(table, sp.spatial_presets()["turntable4"])
    again = work / "again.npz"
    loaded.save(again)
    _same(loaded, sp.SpatialTable.load(again))
    # extra samples (e.g. from --update-table) and JAX arrays survive too
    grown = loaded.with_extra_samples(loaded.centre[None] + [0.7, 0.1, 0.2],
                                      loaded.q[0, :1], loaded.lam[0, :1])
    grown = dataclasses.replace(grown, centre=jnp.asarray(grown.centre))
    grown.save(again)
    _same(grown, sp.SpatialTable.load(again))


def test_urdf_train_solve_matches_the_preset(work, urdf_file, tasks, solved, capsys):
    table = work / "urdf.npz"
    code, stdout, _ = run(["train", "--arm", urdf_file, "--tip", "tool", *TRAINING, "--out",
                           table], capsys)
    assert code == 0 and "trained turntable4 (spatial, 4 joints)" in stdout
    out = work / "urdf_out.csv"
    code, _, _ = run(["solve", "--arm", urdf_file, "--tip", "tool", "--table", table,
                      "--tasks", tasks, "--out", out], capsys)
    assert code == 0
    rows = list(csv.DictReader(out.open()))
    _check_constraint(sp.SpatialTable.load(table).arm, rows)
    assert [r["status"] for r in rows] == [r["status"] for r in solved]
    for ours, preset in zip(rows, solved):  # the same arm: the same optima
        if ours["status"] == "converged":
            assert float(ours["eta"]) == pytest.approx(float(preset["eta"]), abs=1e-7)
    # the URDF chain has the preset's names but not its arrays: the table knows
    code, _, err = run(["solve", "--arm", "turntable4", "--table", table, "--tasks", tasks,
                        "--out", work / "no.csv"], capsys)
    assert code == 2 and "differs" in err and not (work / "no.csv").exists()


@pytest.mark.slow
@pytest.mark.parametrize("gif", [True, False])
def test_track_with_table_writes_csv_and_animation(work, table, monkeypatch, capsys, gif):
    from matplotlib import animation
    if not gif:  # the PNG strip when no GIF writer is available
        monkeypatch.setattr(animation.PillowWriter, "isAvailable", classmethod(lambda c: False))
    out = work / f"track_{gif}"
    keyed = [] if gif else ["--mode", "keyed", "--stride", 2]  # keys 0, 2, 3; waypoint 1 between
    code, stdout, _ = run(["track", "--table", table, "--trajectory", "circle", "--points", 4,
                           "--check", 2, *keyed, "--out", out], capsys)
    assert code == 0
    report = json.loads(stdout)
    assert report["points"] == 4 and report["checked_points"] == 2
    assert report["mode"] == ("coin" if gif else "keyed") and report.get("stride") == (None if gif else 2)
    assert report["converged"] == 4 and report["global_rate"] == 1.0
    rows = list(csv.DictReader((out / "track.csv").open()))
    assert list(rows[0])[:4] == ["index", "px", "py", "pz"] and len(rows) == 4
    assert [int(r["index"]) for r in rows] == [0, 1, 2, 3]
    _check_constraint(sp.spatial_presets()["turntable4"], rows)
    name = "track.gif" if gif else "track_strip.png"
    assert report["animation"] == name and (out / name).stat().st_size > 0
    assert (out / "summary.json").exists() and (out / "spatial_track.png").exists()


# ------------------------------------------------------------------------------ errors
def _corrupt(work, table, name, edit):
    """A copy of the table with its arrays edited (edit: dict -> dict)."""
    with np.load(table) as data:
        arrays = edit({k: data[k] for k in data.files})
    path = work / name
    np.savez(path, **arrays)
    return path


@pytest.fixture(scope="module")
def bad_tables(work, table, planar4_table):
    planar = work / "planar.npz"  # the first wave's planar format had arm_json, no format tag
    np.savez(planar, format_version=np.asarray(1), arm_json=np.asarray("{}"))
    planar4_table.save(work / "planar4.npz")
    truncated = work / "truncated.npz"
    truncated.write_bytes(table.read_bytes()[:2000])
    return {
        "planar": planar, "planar_table": work / "planar4.npz", "truncated": truncated,
        "version": _corrupt(work, table, "v99.npz",
                            lambda a: {**a, "format_version": np.asarray(99)}),
        "missing": _corrupt(work, table, "missing.npz",
                            lambda a: {k: v for k, v in a.items() if k != "fits.coeffs"}),
        "rays": _corrupt(work, table, "rays.npz",
                         lambda a: {**a, "directions": a["directions"][:-1]}),
    }


@pytest.mark.parametrize("which, fragment", [
    ("planar", "a planar table of an older coin_jax (format 1)"),
    ("truncated", "truncated or corrupt"),
    ("version", f"format_version 99, this coin_jax reads {FORMAT_VERSION}"),
    ("missing", "missing entry 'fits.coeffs'"),
    ("rays", "rays x"),
])
def test_load_errors_name_the_file(bad_tables, which, fragment):
    path = bad_tables[which]
    with pytest.raises(ValueError) as info:
        sp.SpatialTable.load(path)
    message = str(info.value)
    assert message.startswith(str(path)) and fragment in message and "\n" not in message


def test_load_checks_the_chain(table):
    chain = sp.spatial_presets()["turntable4"]
    heavier = dataclasses.replace(chain, link_masses=chain.link_masses * 1.01)
    with pytest.raises(ValueError, match="trained for arm 'turntable4'.*link_masses differs"):
        sp.SpatialTable.load(table, heavier)
    renamed = dataclasses.replace(chain, joint_names=("a", "b", "c", "d"))
    with pytest.raises(ValueError, match="joint_names"):
        sp.SpatialTable.load(table, renamed)


PLANAR_TASKS = "px,py\n1.0,0.2\n"
BAD_ROW = "px,py,pz\n0.8,0.5,0.3\n0.5,abc,0.1\n"


@pytest.mark.parametrize("argv, fragment, names", [
    # wrong-dimension tasks files
    (["solve", "--table", "{table}", "--tasks", "{planar_tasks}"],
     "header must be exactly 'px,py,pz', got 'px,py' (targets for a planar arm", "planar_tasks"),
    (["solve", "--arm", "planar4", "--tasks", "{tasks}"],
     "header must be exactly 'px,py', got 'px,py,pz' (targets for a spatial arm", "tasks"),
    (["solve", "--table", "{table}", "--tasks", "{bad_row}"],
     "row 2, column py: not a number: 'abc'", "bad_row"),
    # tables and arms
    (["solve", "--table", "{planar}", "--arm", "turntable4", "--tasks", "{tasks}"],
     "a planar table of an older coin_jax", "planar"),
    (["solve", "--table", "{planar_table}", "--arm", "turntable4", "--tasks", "{tasks}"],
     "a planar table, but the arm 'turntable4' is a spatial arm", "planar_table"),
    (["solve", "--table", "{table}", "--arm", "planar4", "--tasks", "{tasks}"],
     "a spatial table, but the arm 'planar4' is a planar arm", "table"),
    (["solve", "--table", "{table}", "--arm", "spatial11", "--tasks", "{tasks}"],
     "trained for arm 'turntable4' (4 joints), not for 'spatial11' (11 joints)", "table"),
    (["solve", "--table", "{truncated}", "--tasks", "{tasks}"], "truncated or corrupt",
     "truncated"),
    (["solve", "--table", "{version}", "--tasks", "{tasks}"], "format_version 99", "version"),
    (["solve", "--table", "{work}/nope.npz", "--tasks", "{tasks}"], "no such file", None),
    (["solve", "--tasks", "{tasks}"], "--arm or --table is required", None),
    (["train", "--arm", "turntable4", "--devices", "1", *TRAINING],
     "--devices: spatial training runs on one device", None),
    (["solve", "--arm", "{urdf}", "--table", "{table}", "--tasks", "{tasks}"],
     "--tip LINK is required", "urdf"),
    (["solve", "--arm", "{urdf}", "--tip", "nope", "--table", "{table}", "--tasks", "{tasks}"],
     "tip link 'nope' is not in the URDF", None),
    (["solve", "--arm", "turntable4", "--tip", "tool", "--tasks", "{tasks}"],
     "--tip/--base: only for a URDF arm", None),
    (["train", "--arm", "{work}/missing.urdf", "--tip", "tool", *TRAINING], "no such file",
     None),
    (["train", "--arm", "planar4", "--floor", "0.1", *TRAINING],
     "--floor: only for spatial arms", None),
    (["solve", "--table", "{table}", "--floor", "0.1", "--tasks", "{tasks}"],
     "was trained without a floor; train it again with --floor 0.1", "table"),
    (["track", "--trajectory", "knot"], "--arm or --table is required", None),
    (["track", "--table", "{table}", "--trajectory", "{work}/knott.csv"],
     "--trajectory", None),
    (["track", "--arm", "planar4"], "track needs a spatial arm", None),
    (["track", "--table", "{table}", "--stride", "4"], "--stride: only for --mode keyed", None),
])
def test_errors_are_one_line_exit_2_no_output(work, table, tasks, urdf_file, bad_tables, capsys,
                                              argv, fragment, names):
    files = {"work": work, "table": table, "tasks": tasks, "urdf": urdf_file,
             **bad_tables}
    for name, text in (("planar_tasks", PLANAR_TASKS), ("bad_row", BAD_ROW)):
        files[name] = work / f"{name}.csv"
        files[name].write_text(text)
    out = work / ("err_dir" if argv[0] == "track" else "err.npz" if argv[0] == "train"
                  else "err.csv")
    code, _, err = run([str(a).format(**files) for a in argv] + ["--out", out], capsys)
    assert code == 2, err
    assert err.startswith(f"coin-jax {argv[0]}: error: ") and fragment in err, err
    assert len(err.strip().splitlines()) == 1
    if names:
        assert str(files[names]) in err
    assert not out.exists()


@pytest.mark.parametrize("option, value", [("--size", "nan"), ("--distance", "inf"),
                                           ("--size", "-0.1")])
def test_track_refuses_non_finite_lengths(work, table, capsys, option, value):
    """argparse refuses them (its usage line, then one error line naming the option, exit 2)
    before anything is read or written."""
    out = work / "refused"
    with pytest.raises(SystemExit) as info:
        main(["track", "--table", str(table), option, value, "--out", str(out)])
    err = capsys.readouterr().err
    assert info.value.code == 2 and f"argument {option}: expected a" in err
    assert not out.exists()


@pytest.mark.slow
def test_train_and_solve_above_a_floor(work, capsys):
    """`train --floor` makes an atlas whose every sample keeps its joints above the plane;
    `solve` with that table solves above it (the multistart too) and calls a target below it
    unreachable."""
    table, tasks = work / "floor.npz", work / "floor_tasks.csv"
    code, out, err = run(["train", "--arm", "turntable4", "--floor", "-0.25", "--samples", "64",
                          "--seeds", "16", "--out", table], capsys)
    assert code == 0, err
    assert "an atlas of" in out and "joints above the floor y = -0.25 m" in out
    tasks.write_text("px,py,pz\n0.275,-0.165,-0.873\n0.6,0.4,0.1\n0.5,-0.4,0.2\n")
    chain = sp.spatial_presets()["turntable4"]
    for method in ("coin", "multistart"):
        result = work / f"floor_{method}.csv"
        code, _, err = run(["solve", "--table", table, "--method", method, "--tasks", tasks,
                            "--seeds", "16", "--out", result], capsys)
        assert code == 0, err
        rows = list(csv.DictReader(result.open()))
        assert [r["status"] for r in rows] == ["converged", "converged", "unreachable"], method
        for row in rows[:2]:
            lowest = float(jnp.min(sp.joint_heights(chain, jnp.asarray(_q(row)))))
            assert lowest >= -0.25 - 1e-9, (method, row)
