"""A whole mobile manipulator from its URDF and a robot file (JSON): the arm, the rest of the
robot folded into the arm's base, and the support polygon: a `closed_loop.Case` in one call.

The robot frame is the URDF's root link (e.g. `base_footprint`: on the floor, z up), in
coin_jax's axes (x forward, y up, z = -y of the URDF); the floor is the plane y = `floor`
there. The arm is the chain from the `mount` link to the `tip` link (`urdf.chain_from_urdf`),
its first joint placed by the mount's pose in the robot frame at the base configuration.
Every link the arm does not move (the base, wheels, torso at its lift, head, the other arm)
is folded, at the base configuration, into the chain's `base_mass` and `base_com`, so the
chain's total mass and centre of mass are the whole robot's (tested against Pinocchio).

Robot file keys (docs/mobile.md):
  urdf                path relative to the robot file, or "example-robot-data:ROBOT/FILE"
                      (e.g. "example-robot-data:tiago/tiago_no_hand.urdf")
  mount, tip          link names: the arm runs from mount to tip
  base_configuration  {joint: value} for joints off the arm (rad or m; missing ones at 0;
                      mimic joints follow their leader)
  contacts            links whose origins, projected on the floor, are the contact points
                      (wheels, casters): the polygon is their convex hull
  polygon             or the polygon itself, [[x, z], ...] in the robot frame, boundary order
  floor               the floor's height in the robot frame, m (default 0)
  name                optional (default: the URDF's robot name)
Errors are one-line ValueErrors naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..spatial.chain import SpatialChain
from ..spatial.urdf import (URDF_TO_COIN, UrdfTree, _Body, _inertial, chain_from_urdf,
                            example_robot_urdf, parse_urdf)
from .closed_loop import Case
from .support import SupportPolygon, convex_hull, support_polygon

EXAMPLE_PREFIX = "example-robot-data:"
REQUIRED = ("urdf", "mount", "tip")
OPTIONAL = ("name", "base_configuration", "contacts", "polygon", "floor")
MOVABLE = ("revolute", "continuous", "prismatic")


class Robot(NamedTuple):
    """A mobile manipulator ready for `closed_loop`: the arm in the robot frame, carrying the
    rest of the robot as its base, and the support polygon in the same frame."""

    name: str
    arm: SpatialChain
    support: SupportPolygon
    urdf: Path
    mount: str
    tip: str
    base_configuration: dict   # every movable joint off the arm -> its value (rad or m)
    contacts: tuple            # contact links ((): an explicit polygon)

    def case(self, target, **sampling) -> Case:
        """The closed loop's Case for a grasp point `target` (3,) in the robot frame
        (`Case`'s period, steps, max_speed, servo_time as keywords)."""
        return Case(self.arm, self.support, jnp.asarray(target, dtype=float), **sampling)


def load_robot(path: str | Path) -> Robot:
    """Read and validate a robot file; ValueError "FILE: field: problem" otherwise."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such robot file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    return robot_from_dict(d, source=str(path), folder=path.parent)


def robot_from_dict(d, source: str = "robot", folder: str | Path = ".") -> Robot:
    """A Robot from the robot file's object; `folder` resolves a relative urdf path."""
    def fail(field, problem):
        raise ValueError(f"{source}: {field}: {problem}")

    if not isinstance(d, dict):
        raise ValueError(f"{source}: top level must be a JSON object")
    unknown = sorted(set(d) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        fail(unknown[0], f"unknown key (allowed: {', '.join(REQUIRED + OPTIONAL)})")
    for field in REQUIRED:
        if field not in d:
            fail(field, "missing")
        if not isinstance(d[field], str) or not d[field]:
            fail(field, f"expected a non-empty string, got {d[field]!r}")
    if ("contacts" in d) == ("polygon" in d):
        fail("contacts", "give either contacts (link names) or polygon ([[x, z], ...]), "
                         "not both" if "contacts" in d else "missing (or give polygon)")
    floor = d.get("floor", 0.0)
    if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not math.isfinite(floor):
        fail("floor", f"expected a finite number, got {floor!r}")

    urdf_path = _urdf_path(d["urdf"], Path(folder), fail)
    try:
        robot = parse_urdf(urdf_path)
    except ValueError as exc:
        fail("urdf", str(exc))
    try:
        tree = UrdfTree(robot)
    except ValueError as exc:
        fail("urdf", str(exc))
    roots = tree.roots()
    if len(roots) != 1:
        fail("urdf", f"expected one root link, found {roots}")
    mount, tip = d["mount"], d["tip"]
    for field, link in (("mount", mount), ("tip", tip)):
        if link not in tree.links:
            fail(field, f"link {link!r} is not in {urdf_path.name}")
    arm_path = tree.path(mount, tip)
    if arm_path is None:
        fail("tip", f"link {tip!r} does not descend from the mount link {mount!r}")
    movable = [j for j in arm_path if j.get("type") in MOVABLE]
    if not movable:
        fail("tip", f"no movable joint between {mount!r} and {tip!r}")
    values = _base_configuration(d.get("base_configuration", {}), tree,
                                 {j.get("name") for j in arm_path}, fail)
    try:
        arm = chain_from_urdf(robot, tip, mount, d.get("name") or robot.get("name") or "robot",
                              joint_values=values)
    except ValueError as exc:
        fail("mount", str(exc))

    poses = tree.poses(roots[0], values)
    moving = tree.descendants(movable[0].find("child").get("link"))
    rest = _Body()
    for link, (rot, pos) in poses.items():
        if link not in moving:
            rest.add(rot, pos, *_inertial(tree.links[link]))
    arm = _in_robot_frame(arm, *poses[mount], rest)

    if "contacts" in d:
        contacts = d["contacts"]
        if not isinstance(contacts, list) or not all(isinstance(c, str) for c in contacts):
            fail("contacts", f"expected a list of link names, got {contacts!r}")
        for link in contacts:
            if link not in tree.links:
                fail("contacts", f"link {link!r} is not in {urdf_path.name}")
            if link in moving:
                fail("contacts", f"link {link!r} moves with the arm")
        points = [(poses[c][1][0], -poses[c][1][1]) for c in contacts]  # URDF (x, y) -> (x, z)
        hull = convex_hull(points) if len(points) >= 3 else np.asarray(points)
        support = support_polygon(hull, floor, f"{source}: contacts")
    else:
        contacts = []
        support = support_polygon(d["polygon"], floor, f"{source}: polygon")
    return Robot(arm.name, arm, support, urdf_path, mount, tip, values, tuple(contacts))


def _urdf_path(spec: str, folder: Path, fail) -> Path:
    if spec.startswith(EXAMPLE_PREFIX):
        robot, _, file = spec[len(EXAMPLE_PREFIX):].partition("/")
        if not robot or not file:
            fail("urdf", f"expected {EXAMPLE_PREFIX}ROBOT/FILE, got {spec!r}")
        try:
            return example_robot_urdf(robot, file)
        except ValueError as exc:
            fail("urdf", str(exc))
    path = Path(spec)
    path = path if path.is_absolute() else folder / path
    if not path.is_file():
        fail("urdf", f"{path}: no such file")
    return path


def _base_configuration(given, tree: UrdfTree, arm_joints, fail) -> dict:
    """Every movable joint off the arm -> its value: the given ones (checked), mimic joints
    from their leader, the others 0."""
    field = "base_configuration"
    if not isinstance(given, dict):
        fail(field, f"expected an object {{joint: value}}, got {given!r}")
    for name, value in given.items():
        joint = tree.joints.get(name)
        if joint is None:
            fail(field, f"unknown joint {name!r}")
        if name in arm_joints:
            fail(field, f"joint {name!r} is in the arm (mount to tip)")
        if joint.get("type") not in MOVABLE:
            fail(field, f"joint {name!r} is {joint.get('type')}, not revolute, continuous or "
                        "prismatic")
        if joint.find("mimic") is not None:
            fail(field, f"joint {name!r} mimics {joint.find('mimic').get('joint')!r}; set that "
                        "one")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value):
            fail(field, f"joint {name!r}: expected a finite number, got {value!r}")
        limit = joint.find("limit")
        if joint.get("type") != "continuous" and limit is not None:
            lo, hi = float(limit.get("lower", -math.inf)), float(limit.get("upper", math.inf))
            if not lo <= value <= hi:
                fail(field, f"joint {name!r}: {value} is outside its limits [{lo}, {hi}]")
    values = {name: 0.0 for name, j in tree.joints.items()
              if j.get("type") in MOVABLE and name not in arm_joints}
    values.update({k: float(v) for k, v in given.items()})
    for name in values:
        mimic = tree.joints[name].find("mimic")
        if mimic is not None:
            leader = values.get(mimic.get("joint"), 0.0)
            values[name] = float(mimic.get("multiplier", 1.0)) * leader + \
                float(mimic.get("offset", 0.0))
    return values


def _in_robot_frame(arm: SpatialChain, mount_rot, mount_pos, rest: _Body) -> SpatialChain:
    """The chain (built in the mount's frame) with its first joint placed by the mount's pose
    in the robot frame, and the rest of the robot as its base."""
    c = URDF_TO_COIN
    turn = c @ mount_rot @ c.T  # the mount's rotation in coin axes
    origin_xyz = arm.origin_xyz.at[0].set(jnp.asarray(c @ mount_pos + turn @ arm.origin_xyz[0]))
    origin_rot = arm.origin_rot.at[0].set(jnp.asarray(turn @ np.asarray(arm.origin_rot[0])))
    return dataclasses.replace(arm, origin_xyz=origin_xyz, origin_rot=origin_rot,
                               base_mass=jnp.asarray(rest.mass),
                               base_com=jnp.asarray(c @ rest.com()))
