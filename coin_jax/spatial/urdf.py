"""URDF import: a `SpatialChain` from a base link to a named tip link (xml.etree only).

Frames: URDF is z-up; coin_jax is y-up (x forward, y up, z lateral). The import converts at
this boundary only, by the proper rotation C (urdf x, y, z -> coin x, -z, y as columns, i.e.
coin = (x_u, z_u, -y_u)) applied to the base frame: the first joint's origin and the base
link's COM. Everything downstream stays in the URDF's own link frames, so FK in coin_jax
equals C times the URDF's FK.

Joints on the base -> tip path: revolute joints become chain joints; continuous joints become
unbounded revolute joints; fixed joints are folded into their neighbours (mass, COM and
inertia by the parallel-axis theorem, origins composed); prismatic, floating and planar
joints and mimic joints are rejected with an error naming the joint. Subtrees off the path
(grippers' fingers, sensors) are frozen at zero joint values (or at `joint_values`) and
folded into the link they hang from, so the chain's total mass is the robot's. Links without
<inertial> are massless (tool frames); an <inertial> without <mass>, or a chain whose moving
links carry no mass at all, is an error naming the link.

Exactly flat trailing joints (`flat_joints="freeze"`, the default): a last joint whose axis
passes through the tip and whose link's centre of mass lies on that axis (a UR wrist 3 with
tool0, or any tool flange roll) moves neither the tip nor eta, so every optimum has a zero
eigenvalue in that direction and a strict-minimum test rejects it. Such a joint is folded into
the previous link as a fixed joint at its zero angle (repeatedly, while the new last joint is
flat too); the chain is then the robot with that joint held at 0, exactly (FLAT_TOL is
round-off), and its answers are the robot's answers with the frozen joints at 0.
`flat_joints="keep"` keeps them (for a solver that classifies flat directions).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .chain import SpatialChain

URDF_TO_COIN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
REJECTED = ("prismatic", "floating", "planar")
FLAT_JOINTS = ("freeze", "keep")
# m (tip off the axis) and kg m (mass moment off the axis): a flat joint's offsets are the
# file's round-off; freezing it changes no eta by more than 2 FLAT_TOL, far below REFERENCE_TOL
FLAT_TOL = 1e-9


def _floats(text, field, count=3):
    try:
        values = [float(v) for v in (text or "").split()]
    except ValueError:
        values = []
    if len(values) != count:
        raise ValueError(f"{field}: expected {count} numbers, got {text!r}")
    return np.array(values)


def rpy_matrix(rpy):
    """URDF fixed-axis roll, pitch, yaw: R = Rz(y) Ry(p) Rx(r)."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(element, where):
    """(R, p) of an <origin> child (identity when absent)."""
    o = element.find("origin")
    if o is None:
        return np.eye(3), np.zeros(3)
    return (rpy_matrix(_floats(o.get("rpy", "0 0 0"), f"{where} origin rpy")),
            _floats(o.get("xyz", "0 0 0"), f"{where} origin xyz"))


def _inertial(link):
    """(mass, COM, inertia about the COM) in the link frame; zeros without <inertial>."""
    name = f"link {link.get('name')!r}"
    el = link.find("inertial")
    if el is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    rot, com = _origin(el, name)
    mass_el, inertia_el = el.find("mass"), el.find("inertia")
    if mass_el is None:
        raise ValueError(f"{name}: <inertial> has no <mass>")
    mass = _floats(mass_el.get("value"), f"{name} mass", 1)[0]
    if not np.isfinite(mass) or mass < 0:
        raise ValueError(f"{name}: mass must be finite and non-negative, got {mass}")
    inertia = np.zeros((3, 3))
    if inertia_el is not None:
        get = lambda k: float(inertia_el.get(k, 0.0))  # noqa: E731
        inertia = np.array([[get("ixx"), get("ixy"), get("ixz")],
                            [get("ixy"), get("iyy"), get("iyz")],
                            [get("ixz"), get("iyz"), get("izz")]])
    return mass, com, rot @ inertia @ rot.T


class _Body:
    """Accumulated mass, first moment and inertia about the frame origin, in one frame."""

    def __init__(self):
        self.mass, self.moment, self.inertia = 0.0, np.zeros(3), np.zeros((3, 3))

    def add(self, rot, pos, mass, com, inertia):
        c = pos + rot @ com
        self.mass += mass
        self.moment += mass * c
        self.inertia += rot @ inertia @ rot.T + mass * (c @ c * np.eye(3) - np.outer(c, c))

    def com(self):
        return self.moment / self.mass if self.mass > 0 else np.zeros(3)

    def inertia_about_com(self):
        c = self.com()
        return self.inertia - self.mass * (c @ c * np.eye(3) - np.outer(c, c))


def load_urdf(path: str | Path, tip: str, base: str | None = None, name: str | None = None,
              flat_joints: str = "freeze") -> SpatialChain:
    """Build the chain from `base` (default: the root link) to link `tip`; see the module doc
    (`flat_joints`: "freeze" or "keep" exactly flat trailing joints)."""
    if flat_joints not in FLAT_JOINTS:
        raise ValueError(f"flat_joints: expected one of {FLAT_JOINTS}, got {flat_joints!r}")
    path = Path(path)
    root = parse_urdf(path)
    return chain_from_urdf(root, tip, base, name or root.get("name") or path.stem, flat_joints)


def parse_urdf(path: str | Path) -> ET.Element:
    """The <robot> element of a URDF file; ValueError naming the file when it is missing or
    not XML."""
    try:
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except ET.ParseError as exc:
        raise ValueError(f"{path}: not valid XML ({exc})") from None


def joint_axis(joint: ET.Element) -> np.ndarray:
    """A joint's <axis> (URDF's default x when absent), as written (not normalised)."""
    axis_el = joint.find("axis")
    return _floats(axis_el.get("xyz"), f"joint {joint.get('name')!r} axis") \
        if axis_el is not None else np.array([1.0, 0.0, 0.0])


def joint_motion(joint: ET.Element, value: float):
    """(R, p) of a joint's motion at `value` in its frame after <origin>: a turn about the
    axis (revolute, continuous), a slide along it (prismatic); identity for other types."""
    kind = joint.get("type")
    if value == 0 or kind not in ("revolute", "continuous", "prismatic"):
        return np.eye(3), np.zeros(3)
    axis = joint_axis(joint)
    axis = axis / np.linalg.norm(axis)
    if kind == "prismatic":
        return np.eye(3), axis * value
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(value) * k + (1 - np.cos(value)) * k @ k, np.zeros(3)


class UrdfTree:
    """The links and joints of a parsed <robot> as a tree: links and joints by name, each
    link's parent joint and child joints."""

    def __init__(self, robot: ET.Element):
        self.links = {link.get("name"): link for link in robot.findall("link")}
        self.joints, self.parent_of, self.children = {}, {}, {}
        for j in robot.findall("joint"):
            p, c = j.find("parent"), j.find("child")
            if p is None or c is None:
                raise ValueError(f"joint {j.get('name')!r}: needs <parent> and <child>")
            self.joints[j.get("name")] = j
            self.parent_of[c.get("link")] = j
            self.children.setdefault(p.get("link"), []).append(j)

    def roots(self) -> list:
        """The links without a parent joint (one in a valid URDF)."""
        return [k for k in self.links if k not in self.parent_of]

    def path(self, base: str, tip: str):
        """The joints from base to tip, or None when tip does not descend from base."""
        out, link = [], tip
        while link != base:
            if link not in self.parent_of:
                return None
            out.append(self.parent_of[link])
            link = out[-1].find("parent").get("link")
        return out[::-1]

    def descendants(self, link: str) -> set:
        """The link and every link below it."""
        out, stack = set(), [link]
        while stack:
            k = stack.pop()
            out.add(k)
            stack.extend(j.find("child").get("link") for j in self.children.get(k, []))
        return out

    def poses(self, root: str, values: dict) -> dict:
        """Every link below `root` -> its (R, p) in root's frame (URDF axes) at joint
        `values` (joint name -> value, missing ones at 0)."""
        out, stack = {root: (np.eye(3), np.zeros(3))}, [root]
        while stack:
            link = stack.pop()
            for j in self.children.get(link, []):
                child = j.find("child").get("link")
                out[child] = child_pose(j, *out[link], values.get(j.get("name"), 0.0))
                stack.append(child)
        return out


def child_pose(joint: ET.Element, rot, pos, value: float = 0.0):
    """(R, p) of a joint's child link from its parent's (rot, pos): <origin>, then the
    joint's motion at `value` (`joint_motion`)."""
    r, p = _origin(joint, f"joint {joint.get('name')!r}")
    mr, mp = joint_motion(joint, value)
    return rot @ r @ mr, pos + rot @ (p + r @ mp)


def chain_from_urdf(robot: ET.Element, tip: str, base: str | None = None,
                    name: str = "robot", flat_joints: str = "freeze",
                    joint_values: dict | None = None) -> SpatialChain:
    """The chain of `load_urdf` from a parsed <robot>; `joint_values` (joint name -> value)
    sets the joints of the subtrees off the path, folded into their links (default 0)."""
    joint_values = joint_values or {}
    tree = UrdfTree(robot)
    links, children = tree.links, tree.children
    if base is None:
        roots = tree.roots()
        if len(roots) != 1:
            raise ValueError(f"URDF: expected one root link, found {roots}")
        base = roots[0]
    for field, link in (("base", base), ("tip", tip)):
        if link not in links:
            raise ValueError(f"{field} link {link!r} is not in the URDF")
    path = tree.path(base, tip)  # joints from base to tip
    if path is None:
        raise ValueError(f"tip link {tip!r} does not descend from base link {base!r}")
    on_path = {j.get("name") for j in path}
    for j in path:
        kind = j.get("type")
        if kind in REJECTED:
            raise ValueError(f"joint {j.get('name')!r}: {kind} joints are not supported "
                             "(revolute, continuous and fixed only; choose a base link beyond it)")
        if kind not in ("revolute", "continuous", "fixed"):
            raise ValueError(f"joint {j.get('name')!r}: unknown joint type {kind!r}")
        if j.find("mimic") is not None:
            raise ValueError(f"joint {j.get('name')!r}: mimic joints are not supported")

    def fold(body, link_name, rot, pos):
        """Add a link and every subtree off the path hanging from it (frozen at q = 0)."""
        body.add(rot, pos, *_inertial(links[link_name]))
        for j in children.get(link_name, []):
            if j.get("name") not in on_path:
                fold(body, j.find("child").get("link"),
                     *child_pose(j, rot, pos, joint_values.get(j.get("name"), 0.0)))

    # walk the path: fixed joints compose into the pending origin (rot, pos), expressed in
    # the frame of the last movable joint (or the base link)
    bodies, origins, axes, limits, names = [_Body()], [], [], [], []
    rot, pos = np.eye(3), np.zeros(3)
    fold(bodies[0], base, rot, pos)
    for j in path:
        jname = j.get("name")
        r, p = _origin(j, f"joint {jname!r}")
        pos, rot = pos + rot @ p, rot @ r
        if j.get("type") == "fixed":
            fold(bodies[-1], j.find("child").get("link"), rot, pos)
            continue
        axes.append(joint_axis(j))
        limit = j.find("limit")
        if j.get("type") == "continuous" or limit is None:
            limits.append([-np.inf, np.inf])
        else:
            limits.append([float(limit.get("lower", -np.inf)), float(limit.get("upper", np.inf))])
        origins.append((rot, pos))
        names.append(jname)
        bodies.append(_Body())
        rot, pos = np.eye(3), np.zeros(3)
        fold(bodies[-1], j.find("child").get("link"), rot, pos)
    if len(names) < 1:
        raise ValueError(f"no revolute or continuous joint between {base!r} and {tip!r}")
    while flat_joints == "freeze" and len(names) > 1 and _flat(axes[-1], pos, bodies[-1]):
        # fold the last joint's link into the previous one at q = 0; the tip moves with it
        r, p = origins.pop()
        body = bodies.pop()
        bodies[-1].add(r, p, body.mass, body.com(), body.inertia_about_com())
        pos = p + r @ pos
        axes.pop(), limits.pop(), names.pop()
    if sum(b.mass for b in bodies[1:]) <= 0:
        raise ValueError(f"no <inertial> mass on the moving links between {base!r} and {tip!r}")
    # z-up -> y-up at the boundary: the base frame only
    origin_rot = [r for r, _ in origins]
    origin_xyz = [p for _, p in origins]
    origin_rot[0] = URDF_TO_COIN @ origin_rot[0]
    origin_xyz[0] = URDF_TO_COIN @ origin_xyz[0]
    moving = bodies[1:]
    return SpatialChain.create(
        origin_xyz, axes, [b.mass for b in moving], [b.com() for b in moving], pos,
        origin_rot=origin_rot, link_inertias=[b.inertia_about_com() for b in moving],
        joint_limits=limits, base_mass=bodies[0].mass, base_com=URDF_TO_COIN @ bodies[0].com(),
        name=name, joint_names=names)


def _flat(axis, tip, body) -> bool:
    """Whether turning about `axis` (through the frame origin) moves neither the tip nor the
    body's centre of mass (`FLAT_TOL`)."""
    norm = np.linalg.norm(axis)
    if norm == 0:  # SpatialChain.create names the joint
        return False
    a = axis / norm
    return np.linalg.norm(np.cross(tip, a)) <= FLAT_TOL and \
        np.linalg.norm(np.cross(body.moment, a)) <= FLAT_TOL


def example_robot_urdf(robot: str = "panda", file: str = "panda.urdf") -> Path:
    """Path of a URDF in the optional `example-robot-data` wheel (the `robots` extra: its
    files lie under cmeel.prefix/share/example-robot-data/robots/{robot}_description/, in
    urdf/ or robots/); ValueError when the wheel or the file is not there."""
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ValueError("example-robot-data is not installed (pip install "
                         "example-robot-data)") from None
    folder = f"cmeel.prefix/share/example-robot-data/robots/{robot}_description"
    for sub in ("urdf", "robots"):
        found = Path(dist.locate_file(f"{folder}/{sub}/{file}"))
        if found.exists():
            return found
    raise ValueError(f"{Path(dist.locate_file(folder))}/urdf/{file}: not in this "
                     "example-robot-data wheel")


class ExampleRobot(NamedTuple):
    """A serial arm of example-robot-data: its description folder, file, tip and base."""

    robot: str
    file: str
    tip: str
    base: str | None = None  # None: the root link

    def path(self) -> Path:
        return example_robot_urdf(self.robot, self.file)

    def load(self, **options) -> SpatialChain:
        """The chain (`load_urdf` options, e.g. flat_joints)."""
        return load_urdf(self.path(), tip=self.tip, base=self.base, **options)


# the arms docs/urdf.md reports on; TIAGo's arms start above the prismatic torso lift
EXAMPLE_ROBOTS = {
    "panda": ExampleRobot("panda", "panda.urdf", "panda_hand_tcp"),
    "xarm7": ExampleRobot("xarm", "xarm7.urdf", "link_eef"),
    "ur5": ExampleRobot("ur", "ur5_robot.urdf", "tool0"),
    "kinova": ExampleRobot("kinova", "kinova.urdf", "j2s6s200_end_effector"),
    "z1": ExampleRobot("z1", "z1.urdf", "link06"),
    "tiago": ExampleRobot("tiago", "tiago_no_hand.urdf", "arm_tool_link", "torso_lift_link"),
    "tiago_pro": ExampleRobot("tiago_pro", "tiago_pro.urdf", "arm_left_tool_link",
                              "torso_lift_link"),
}
