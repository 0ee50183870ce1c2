"""The whole robot of a robot file against Pinocchio's model of the full URDF (an
independent parser and kinematics): total mass and centre of mass at random base
configurations (torso lift, head, the other arm, fingers) and arm postures, and, with no
load, every margin positive exactly when Pinocchio's centre of mass projects inside the
support polygon. Robots: examples/robots/*.json (TIAGo, TIAGo Pro) and the hand-written cart.

Pinocchio gets a free-flyer root at the identity, so the links fixed to the URDF's root
(the base) keep their mass (a fixed-base model drops them); mimic joints get the values
the robot file derived from their leaders."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import missing_robot_data, pin_configuration

from coin_jax import mobile
from coin_jax.spatial import urdf

pytestmark = pytest.mark.robots
try:  # part of the robots extra
    import pinocchio as pin
except ImportError as exc:
    pin, PIN_MISSING = None, f"pinocchio is not installed: {exc}"

ROOT = Path(__file__).parents[2]
FILES = {"tiago": ROOT / "examples/robots/tiago.json",
         "tiago_pro": ROOT / "examples/robots/tiago_pro.json",
         "cart": ROOT / "tests/mobile/data/cart.json"}
TOL = 1e-9
N_CONFIGURATIONS = 4
N_POSTURES = 8
N_SHIFTS = 64


def _limits(joint):
    limit = joint.find("limit")
    if joint.get("type") == "continuous" or limit is None:
        return -np.pi, np.pi
    return float(limit.get("lower")), float(limit.get("upper"))


def _random_base(robot, rng) -> dict:
    """A random value within its limits for every joint off the arm the file may set."""
    tree = urdf.parse_urdf(robot.urdf)
    joints = {j.get("name"): j for j in tree.findall("joint")}
    return {name: float(rng.uniform(*_limits(joints[name])))
            for name in robot.base_configuration if joints[name].find("mimic") is None}


def _inside(vertices, point):
    """Strictly inside a convex polygon given in boundary order (either sense)."""
    edges = np.roll(vertices, -1, 0) - vertices
    rel = point - vertices
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


@pytest.fixture(scope="module", params=sorted(FILES))
def robot(request, example_robot):
    if pin is None:
        missing_robot_data(PIN_MISSING)
    if request.param != "cart":
        example_robot(request.param)  # skips (or fails in CI) without example-robot-data
    spec = json.loads(FILES[request.param].read_text())
    return spec, FILES[request.param].parent


def test_whole_robot_mass_and_centre_of_mass_match_pinocchio(robot):
    spec, folder = robot
    rng = np.random.default_rng(7)
    com = jax.jit(mobile.centre_of_mass)
    first = mobile.robot_from_dict(spec, "robot", folder)
    model = pin.buildModelFromUrdf(str(first.urdf), pin.JointModelFreeFlyer())
    data = model.createData()
    limits = np.asarray(first.arm.joint_limits).clip(-np.pi, np.pi)
    checked = 0
    for _ in range(N_CONFIGURATIONS):
        base = _random_base(first, rng)
        r = mobile.robot_from_dict({**spec, "base_configuration": base}, "robot", folder)
        for q in rng.uniform(limits[:, 0], limits[:, 1], (N_POSTURES, r.arm.n)):
            values = {**r.base_configuration, **dict(zip(r.arm.joint_names, q))}
            expected = pin.centerOfMass(model, data, pin_configuration(model, values))
            assert r.arm.total_mass == pytest.approx(data.mass[0], abs=TOL)
            np.testing.assert_allclose(np.asarray(com(r.arm, jnp.asarray(q))),
                                       urdf.URDF_TO_COIN @ expected, atol=TOL)
            checked += 1
    assert checked == N_CONFIGURATIONS * N_POSTURES


def test_no_load_margins_are_positive_exactly_when_the_centre_of_mass_is_inside(robot):
    """The polygon shifted at random so that the centre of mass falls inside some and
    outside others; margins from coin_jax, inside from Pinocchio's centre of mass."""
    spec, folder = robot
    rng = np.random.default_rng(11)
    r = mobile.robot_from_dict(spec, "robot", folder)
    model = pin.buildModelFromUrdf(str(r.urdf), pin.JointModelFreeFlyer())
    data = model.createData()
    limits = np.asarray(r.arm.joint_limits).clip(-np.pi, np.pi)
    size = float(np.max(np.ptp(np.asarray(r.support.vertices), 0)))
    margins = jax.jit(mobile.margins)
    outcomes = set()
    for q in rng.uniform(limits[:, 0], limits[:, 1], (N_POSTURES, r.arm.n)):
        values = {**r.base_configuration, **dict(zip(r.arm.joint_names, q))}
        c = urdf.URDF_TO_COIN @ pin.centerOfMass(model, data, pin_configuration(model, values))
        for shift in rng.uniform(-size, size, (N_SHIFTS, 2)):
            polygon = r.support._replace(vertices=r.support.vertices + shift)
            m = np.asarray(margins(mobile.Case(r.arm, polygon, jnp.zeros(3)), jnp.asarray(q),
                                   jnp.zeros(3)))
            inside = _inside(np.asarray(polygon.vertices), c[[0, 2]])
            assert bool(np.all(m > 0)) == inside
            outcomes.add(inside)
    assert outcomes == {True, False}
