"""The robot file (`mobile.load_robot`) on a small hand-written mobile manipulator
(tests/mobile/data/cart.urdf: a 4-wheel cart with a lift, a head, a 4-joint arm and a gripper
whose second finger mimics the first): the whole robot's mass and centre of mass, the support
polygon from the wheels, and one-line errors naming the file and the field."""

import json
from pathlib import Path

import numpy as np
import pytest

from coin_jax import mobile

DATA = Path(__file__).parent / "data"
CART = json.loads((DATA / "cart.json").read_text())
URDF_MASS = 36.7       # the sum of every <mass> in cart.urdf
LIFTED_MASS = 12.7     # torso, head, arm and fingers: what the lift raises


def robot(tmp_path, **changes):
    d = {**CART, "urdf": str(DATA / "cart.urdf"), **changes}
    d = {k: v for k, v in d.items() if v is not None}
    path = tmp_path / "robot.json"
    path.write_text(json.dumps(d))
    return mobile.load_robot(path)


def test_the_cart_is_the_arm_on_the_rest_of_the_robot():
    r = mobile.load_robot(DATA / "cart.json")
    assert r.arm.joint_names == ("arm_1_joint", "arm_2_joint", "arm_3_joint", "arm_4_joint")
    assert r.arm.total_mass == pytest.approx(URDF_MASS, abs=1e-12)
    # the wheels' origins on the floor, URDF (x, y) -> (x, z = -y), in boundary order
    assert sorted(map(tuple, np.asarray(r.support.vertices).round(12))) == \
        [(-0.25, -0.2), (-0.25, 0.2), (0.25, -0.2), (0.25, 0.2)]
    assert float(r.support.floor) == 0.0
    assert r.base_configuration["finger_mimic_joint"] == -0.4  # follows finger_joint
    assert r.base_configuration["wheel_front_left_joint"] == 0.0  # not given: 0
    case = r.case([0.6, 0.7, 0.0], steps=10)
    assert case.steps == 10 and case.arm is r.arm


def test_the_lift_raises_the_centre_of_mass_by_its_share_of_the_mass(tmp_path):
    """Independent of the folding: raising the lift by h raises the torso, head, arm and
    gripper, so the whole robot's centre of mass rises by h * 12.7 / 36.7 and nothing else
    moves (the arm's joints and the head fixed)."""
    q = np.array([0.3, -0.5, 0.8, 0.4])
    low, high = (robot(tmp_path, base_configuration={"lift_joint": h, "head_joint": 0.5})
                 for h in (0.0, 0.25))
    shift = np.asarray(mobile.centre_of_mass(high.arm, q) - mobile.centre_of_mass(low.arm, q))
    np.testing.assert_allclose(shift, [0.0, 0.25 * LIFTED_MASS / URDF_MASS, 0.0], atol=1e-12)


def test_an_explicit_polygon_and_floor(tmp_path):
    r = robot(tmp_path, contacts=None, polygon=[[-0.3, -0.2], [0.3, -0.2], [0.3, 0.2]],
              floor=-0.01)
    assert np.asarray(r.support.vertices).shape == (3, 2) and float(r.support.floor) == -0.01
    assert r.contacts == ()


@pytest.mark.parametrize("changes, field, words", [
    ({"polygon": [[0, 0], [1, 0], [0.2, 0.2], [0, 1]], "contacts": None}, "polygon",
     "convex"),
    ({"polygon": [[0, 0], [1, 0]], "contacts": None}, "polygon", "at least three"),
    ({"contacts": ["wheel_front_left_link", "wheel_rear_left_link"]}, "contacts",
     "at least three"),
    ({"contacts": ["wheel_front_left_link", "nope", "wheel_rear_left_link"]}, "contacts",
     "'nope' is not in cart.urdf"),
    ({"contacts": ["wheel_front_left_link", "tool_link", "wheel_rear_left_link"]}, "contacts",
     "moves with the arm"),
    ({"polygon": [[0, 0], [1, 0], [0, 1]]}, "contacts", "not both"),
    ({"contacts": None}, "contacts", "missing"),
    ({"mount": "nope"}, "mount", "link 'nope' is not in cart.urdf"),
    ({"tip": "nope"}, "tip", "link 'nope' is not in cart.urdf"),
    ({"tip": "wheel_front_left_link"}, "tip", "does not descend from the mount"),
    ({"mount": None}, "mount", "missing"),
    ({"tip": None}, "tip", "missing"),
    ({"urdf": None}, "urdf", "missing"),
    ({"urdf": "no_such.urdf"}, "urdf", "no such file"),
    ({"urdf": "example-robot-data:tiago"}, "urdf", "ROBOT/FILE"),
    ({"base_configuration": {"torso_joint": 0.1}}, "base_configuration",
     "unknown joint 'torso_joint'"),
    ({"base_configuration": {"arm_2_joint": 0.1}}, "base_configuration", "is in the arm"),
    ({"base_configuration": {"base_joint": 0.1}}, "base_configuration", "is fixed"),
    ({"base_configuration": {"finger_mimic_joint": 0.1}}, "base_configuration",
     "mimics 'finger_joint'"),
    ({"base_configuration": {"lift_joint": 0.5}}, "base_configuration", "outside its limits"),
    ({"base_configuration": {"lift_joint": "high"}}, "base_configuration",
     "expected a finite number"),
    ({"base_configuration": [0.1]}, "base_configuration", "expected an object"),
    ({"floor": "low"}, "floor", "expected a finite number"),
    ({"lift": 0.1}, "lift", "unknown key"),
])
def test_bad_robot_files_name_the_file_and_the_field(tmp_path, changes, field, words):
    with pytest.raises(ValueError) as err:
        robot(tmp_path, **changes)
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'robot.json'}: {field}: "), message
    assert words in message and "\n" not in message


def test_a_robot_file_that_is_not_json(tmp_path):
    path = tmp_path / "robot.json"
    path.write_text("{urdf: 1")
    with pytest.raises(ValueError, match="robot.json: invalid JSON at line 1"):
        mobile.load_robot(path)
    with pytest.raises(ValueError, match="no such robot file"):
        mobile.load_robot(tmp_path / "missing.json")
