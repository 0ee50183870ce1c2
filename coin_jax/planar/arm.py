"""Planar n-link arm model: a validated JAX pytree, JSON I/O and presets.

Frames (docs/design.md): x forward, y up, gravity along -y. Link i has length l_i, mass M_i and
its centre of mass at l_Gi from its proximal joint (paper eq 4). Angles q_i are absolute
(from the x-axis); the relative joint angles are theta_i = q_i - q_{i-1}.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

MIN_LINKS = 3  # a planar position task (m = 2) needs n >= 3 to be redundant


@dataclasses.dataclass(frozen=True)
class Base:
    """Mobile base carrying the arm (used by the stability condition, eq 20).

    mass: M0 in kg; com: (x, y) of the base's centre of mass in the arm's base frame, m;
    pivot: (x, y) of the tipping contact (the front wheel) in the same frame, m.
    """

    mass: float
    com: tuple[float, float]
    pivot: tuple[float, float]


@dataclasses.dataclass(frozen=True)
class PlanarArm:
    """A planar serial arm; every array has shape (n,) (joint_limits: (n, 2)).

    Arrays are traced (one compiled solve serves every arm with the same n); `name` and
    `base` are static metadata. Build one with `PlanarArm.create`, which validates.
    """

    KIND: ClassVar[str] = "planar"
    link_lengths: jax.Array
    link_masses: jax.Array
    com_offsets: jax.Array
    joint_limits: jax.Array  # (n, 2) [lo, hi] per relative joint, rad; +-inf when unset
    name: str = "arm"
    base: Base | None = None
    # static: any finite joint limit, so the solvers run the interior point of
    # `planar.limits` (set by `create`; `without_limits` drops the limits)
    has_limits: bool = False

    @property
    def n(self) -> int:
        return self.link_lengths.shape[-1]

    @classmethod
    def create(cls, link_lengths, link_masses, com_offsets=None, joint_limits=None,
               name: str = "arm", base: Base | dict | None = None) -> "PlanarArm":
        """Validate user parameters (before any tracing) and build the arm.

        com_offsets defaults to mid-link. Raises ValueError naming the offending field.
        """
        lengths = _float_vector("link_lengths", link_lengths)
        n = lengths.size
        if n < MIN_LINKS:
            raise ValueError(f"link_lengths: need at least {MIN_LINKS} links for a redundant "
                             f"planar position task, got {n}")
        masses = _float_vector("link_masses", link_masses, n)
        coms = lengths / 2 if com_offsets is None else _float_vector("com_offsets", com_offsets, n)
        if np.any(lengths <= 0):
            raise ValueError(f"link_lengths: must be positive, got {lengths.tolist()}")
        if np.any(masses < 0):
            raise ValueError(f"link_masses: must be non-negative, got {masses.tolist()}")
        if np.any(coms < 0) or np.any(coms > lengths):
            raise ValueError("com_offsets: each must lie in [0, link_length], "
                             f"got {coms.tolist()} for lengths {lengths.tolist()}")
        if np.sum(masses) <= 0:
            raise ValueError("link_masses: at least one link must have positive mass")
        limits = _joint_limits(joint_limits, n)
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: must be a non-empty string, got {name!r}")
        return cls(jnp.asarray(lengths), jnp.asarray(masses), jnp.asarray(coms),
                   jnp.asarray(limits), name, _base(base), bool(np.isfinite(limits).any()))

    @property
    def mirror_symmetric(self) -> bool:
        """lo = -hi for every joint: the mirror q -> -q (docs/design.md) keeps the limits."""
        limits = np.asarray(self.joint_limits)
        return bool(np.all(limits[:, 0] == -limits[:, 1]))

    # ----- reachable workspace: an annulus r_min <= |P| <= r_max about the base joint
    @property
    def reach(self) -> float:
        return float(np.sum(np.asarray(self.link_lengths)))

    @property
    def inner_reach(self) -> float:
        lengths = np.asarray(self.link_lengths)
        return float(max(0.0, 2 * lengths.max() - lengths.sum()))

    def to_dict(self) -> dict:
        d = {"kind": "planar", "name": self.name,
             "link_lengths": np.asarray(self.link_lengths).tolist(),
             "link_masses": np.asarray(self.link_masses).tolist(),
             "com_offsets": np.asarray(self.com_offsets).tolist()}
        limits = np.asarray(self.joint_limits)
        if np.isfinite(limits).any():
            d["joint_limits"] = limits.tolist()
        if self.base is not None:
            d["base"] = {"mass": self.base.mass, "com": list(self.base.com),
                         "pivot": list(self.base.pivot)}
        return d


jax.tree_util.register_dataclass(
    PlanarArm, data_fields=["link_lengths", "link_masses", "com_offsets", "joint_limits"],
    meta_fields=["name", "base", "has_limits"])


def without_limits(arm: PlanarArm) -> PlanarArm:
    """The same arm with every joint unbounded (e.g. to measure what the limits cost)."""
    unbounded = jnp.broadcast_to(jnp.array([-jnp.inf, jnp.inf], arm.joint_limits.dtype),
                                 arm.joint_limits.shape)
    return dataclasses.replace(arm, joint_limits=unbounded, has_limits=False)


def _float_vector(field: str, value, n: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a list of numbers, got {value!r}") from None
    if arr.ndim != 1:
        raise ValueError(f"{field}: expected a flat list of numbers, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(f"{field}: expected {n} values (one per link), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: values must be finite, got {arr.tolist()}")
    return arr


def _joint_limits(value, n: int) -> np.ndarray:
    if value is None:
        return np.tile([-np.inf, np.inf], (n, 1))
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"joint_limits: expected [[lo, hi], ...], got {value!r}") from None
    if arr.shape != (n, 2):
        raise ValueError(f"joint_limits: expected {n} pairs [lo, hi], got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr[:, 0] >= arr[:, 1]):
        raise ValueError(f"joint_limits: each pair needs lo < hi, got {arr.tolist()}")
    return arr


def _base(value) -> Base | None:
    if value is None or isinstance(value, Base):
        return value
    if not isinstance(value, dict):
        raise ValueError(f"base: expected an object, got {value!r}")
    unknown = set(value) - {"mass", "com", "pivot"}
    if unknown:
        raise ValueError(f"base: unknown keys {sorted(unknown)} (allowed: mass, com, pivot)")
    try:
        mass = float(value["mass"])
        com = tuple(float(v) for v in value.get("com", (0.0, 0.0)))
        pivot = tuple(float(v) for v in value.get("pivot", (0.0, 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"base: needs mass (kg), com [x, y] and pivot [x, y] (m): {exc}") from None
    if not (math.isfinite(mass) and mass >= 0) or len(com) != 2 or len(pivot) != 2 \
            or not all(map(math.isfinite, com + pivot)):
        raise ValueError(f"base: mass must be finite and >= 0, com and pivot finite [x, y]; got {value}")
    return Base(mass, com, pivot)


# ----------------------------------------------------------------------------- JSON I/O
_ARM_KEYS = {"kind", "name", "link_lengths", "link_masses", "com_offsets", "joint_limits", "base"}


def arm_from_dict(d: dict, source: str = "arm") -> PlanarArm:
    """Build an arm from the ARM.json dictionary; errors are prefixed with `source`."""
    try:
        if not isinstance(d, dict):
            raise ValueError("top level must be a JSON object")
        unknown = set(d) - _ARM_KEYS
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)}")
        if d.get("kind", "planar") != "planar":
            raise ValueError(f"kind: only 'planar' is supported, got {d.get('kind')!r}")
        for key in ("link_lengths", "link_masses"):
            if key not in d:
                raise ValueError(f"{key}: missing")
        return PlanarArm.create(d["link_lengths"], d["link_masses"], d.get("com_offsets"),
                                d.get("joint_limits"), d.get("name", "arm"), d.get("base"))
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def load_arm(path: str | Path) -> PlanarArm:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a UTF-8 text file") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    return arm_from_dict(d, str(path))


def save_arm(arm: PlanarArm, path: str | Path) -> None:
    Path(path).write_text(json.dumps(arm.to_dict(), indent=2) + "\n")


# ----------------------------------------------------------------------------- presets
# The paper gives no parameters for its arms; these are ours (docs/results.md).
_PRESETS = {
    "planar3": dict(description="3-link arm, l=[0.6,0.5,0.4] m, M=[5,3,2] kg, COM mid-link",
                    link_lengths=[0.6, 0.5, 0.4], link_masses=[5.0, 3.0, 2.0]),
    "planar4": dict(description="Section II.F case study: l=[0.5,0.5,0.4,0.3] m, M=[4,3,2,1] kg, "
                                "COM mid-link, reach 1.7 m",
                    link_lengths=[0.5, 0.5, 0.4, 0.3], link_masses=[4.0, 3.0, 2.0, 1.0]),
    "planar7": dict(description="7-link arm, l=[0.35,0.3,0.3,0.25,0.2,0.2,0.15] m, "
                                "M=[3,2.5,2,1.5,1,0.8,0.5] kg, COM mid-link",
                    link_lengths=[0.35, 0.3, 0.3, 0.25, 0.2, 0.2, 0.15],
                    link_masses=[3.0, 2.5, 2.0, 1.5, 1.0, 0.8, 0.5]),
}


def preset_names() -> list[str]:
    return list(_PRESETS)


def preset_description(name: str) -> str:
    return _PRESETS[name]["description"]


def preset(name: str) -> PlanarArm:
    if name not in _PRESETS:
        raise ValueError(f"unknown preset {name!r} (available: {', '.join(_PRESETS)})")
    p = _PRESETS[name]
    return PlanarArm.create(p["link_lengths"], p["link_masses"], name=name)
