"""`coin-jax adapt --robot`: the 3-D closed loop on a whole robot from its robot file. The
hand-written cart (tests/mobile/data) runs fast; TIAGo Pro (example-robot-data) is marked
robots. Bad input: one line, exit 2, nothing written."""

import csv
import json
from pathlib import Path

import pytest

from coin_jax.cli import main

CART = Path(__file__).parents[1] / "mobile" / "data" / "cart.json"
TIAGO_PRO = Path(__file__).parents[2] / "examples" / "robots" / "tiago_pro.json"
FILES = ("summary.json", "timeseries.csv", "mobile_top_view.png", "mobile_timeseries.png")


def _run(tmp_path, robot, *options):
    out = tmp_path / "out"
    code = main(["adapt", "--robot", str(robot), "--out", str(out), *options])
    return code, out


@pytest.mark.slow  # about 40 s on 2 cores: one compilation of the loop and a multistart
def test_the_cart_tips_without_adaptation_and_stands_with_it(tmp_path, capsys):
    code, out = _run(tmp_path, CART, "--duration", "3")
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    s = json.loads((out / "summary.json").read_text())
    assert s["baseline"]["tipped_over"] and s["baseline"]["tip_edge"] is not None
    assert not s["adapted"]["tipped_over"] and s["adapted"]["min_margin"] > 0
    assert s["adapted"]["total_displacement_m"] > 0.01
    assert s["task"]["load_mass"] == pytest.approx(1.25 * s["task"]["static_tipping_load"])
    assert s["robot"]["total_mass"] == pytest.approx(36.7)
    rows = list(csv.DictReader((out / "timeseries.csv").open()))
    assert len(rows) == 150 and {"margin_3", "zmp_x_baseline", "q4"} <= set(rows[0])
    err = capsys.readouterr().err
    assert "closed loop with adaptation" in err and "initial posture" in err


@pytest.mark.parametrize("options, words", [
    (["--load", "-1"], "--load: must be a non-negative number"),
    (["--duration", "0.01"], "--duration: needs at least 3 periods"),
    (["--target", "5", "0", "0"], "target: no posture reaches"),
    (["--scenario", "case-study.json"], "--scenario and --no-adapt are for the planar"),
])
def test_bad_options_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, options, words):
    code, out = _run(tmp_path, CART, *options)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and words in err[-1] and err[-1].startswith("coin-jax adapt: error: ")
    assert not out.exists()


def test_a_bad_robot_file_exits_2_naming_it(tmp_path, capsys):
    bad = tmp_path / "robot.json"
    spec = {**json.loads(CART.read_text()), "urdf": str(CART.parent / "cart.urdf"),
            "mount": "nope"}
    bad.write_text(json.dumps(spec))
    code, out = _run(tmp_path, bad)
    err = capsys.readouterr().err.strip()
    assert code == 2 and err == (f"coin-jax adapt: error: {bad}: mount: link 'nope' is not in "
                                 "cart.urdf")
    assert not out.exists()


def test_task_options_need_a_robot(tmp_path, capsys):
    assert main(["adapt", "--load", "3", "--out", str(tmp_path / "o")]) == 2
    assert "--load: needs --robot" in capsys.readouterr().err


@pytest.mark.robots
def test_tiago_pro(tmp_path, example_robot):
    example_robot("tiago_pro")
    code, out = _run(tmp_path, TIAGO_PRO)
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["baseline"]["tipped_over"] and s["adapted"]["solver_failures"] == 0
    assert s["adapted"]["min_margin"] > s["baseline"]["min_margin"]
