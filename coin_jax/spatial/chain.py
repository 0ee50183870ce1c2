"""Spatial serial chains of revolute joints (paper II.F, Fig 7): the model and its validation.

Frames (docs/design.md): x forward, y up, z lateral, gravity along -y; eta is normalised by g.
Joint i sits at `origin_xyz[i]` in the frame of joint i-1 (the base frame for i = 0), its
frame is turned by `origin_rot[i]` and then by the joint angle q_i about `axes[i]` (a unit
vector in its own frame); link i (mass, COM, inertia) is fixed to joint i's moved frame and
the tip point `tip_xyz` to the last one. q are the relative joint angles of a real robot.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

MIN_JOINTS = 4  # a spatial position task (m = 3) needs n >= 4 to be redundant


@dataclasses.dataclass(frozen=True)
class SpatialChain:
    """A serial chain of n revolute joints; array shapes in the comments.

    Arrays are traced (one compiled solve serves every chain with the same n); names are
    static. Build one with `SpatialChain.create`, which validates.
    """

    KIND: ClassVar[str] = "spatial"
    origin_xyz: jax.Array     # (n, 3) joint i's position in joint i-1's frame, m
    origin_rot: jax.Array     # (n, 3, 3) joint i's fixed rotation from joint i-1's frame
    axes: jax.Array           # (n, 3) unit joint axes in their own frames
    link_masses: jax.Array    # (n,) kg
    link_coms: jax.Array      # (n, 3) COM of link i in joint i's frame, m
    link_inertias: jax.Array  # (n, 3, 3) about the COM, in joint i's frame, kg m^2
    joint_limits: jax.Array   # (n, 2) [lo, hi], rad; +-inf when unbounded
    tip_xyz: jax.Array        # (3,) tip point in the last joint's frame, m
    base_mass: jax.Array      # () fixed mass of the base link, kg (a constant moment)
    base_com: jax.Array       # (3,) its COM in the base frame, m
    # eq 1's external terms, base frame, normalised by g like eta (a 2 kg payload held at the
    # tip is tip_force = (0, -2, 0)); arrays, so a control loop changes them without recompiling
    tip_force: jax.Array        # (3,) external force at the tip, kg
    external_moment: jax.Array  # (3,) external moment about the base origin, kg m
    name: str = "chain"
    joint_names: tuple = ()

    @property
    def n(self) -> int:
        return self.axes.shape[-2]

    @property
    def total_mass(self) -> float:
        return float(np.sum(np.asarray(self.link_masses)) + float(self.base_mass))

    @property
    def reach(self) -> float:
        """Upper bound of |tip - joint 1|: the sum of the joint-to-joint offsets."""
        return float(np.sum(np.linalg.norm(np.asarray(self.origin_xyz)[1:], axis=-1))
                     + np.linalg.norm(np.asarray(self.tip_xyz)))

    @classmethod
    def create(cls, origin_xyz, axes, link_masses, link_coms, tip_xyz, origin_rot=None,
               link_inertias=None, joint_limits=None, base_mass=0.0, base_com=(0.0, 0.0, 0.0),
               tip_force=(0.0, 0.0, 0.0), external_moment=(0.0, 0.0, 0.0),
               name: str = "chain", joint_names=None) -> "SpatialChain":
        """Validate (before any tracing) and build; errors name the joint or link."""
        axes = _array("axes", axes, (None, 3))
        n = axes.shape[0]
        if n < MIN_JOINTS:
            raise ValueError(f"axes: need at least {MIN_JOINTS} joints for a redundant spatial "
                             f"position task, got {n}")
        names = tuple(joint_names) if joint_names is not None else tuple(
            f"joint{i + 1}" for i in range(n))
        if len(names) != n or not all(isinstance(s, str) and s for s in names):
            raise ValueError(f"joint_names: expected {n} non-empty strings, got {names!r}")
        origin_xyz = _array("origin_xyz", origin_xyz, (n, 3))
        rot = np.tile(np.eye(3), (n, 1, 1)) if origin_rot is None else _array(
            "origin_rot", origin_rot, (n, 3, 3))
        masses = _array("link_masses", link_masses, (n,))
        coms = _array("link_coms", link_coms, (n, 3))
        inertia = np.zeros((n, 3, 3)) if link_inertias is None else _array(
            "link_inertias", link_inertias, (n, 3, 3))
        limits = np.tile([-np.inf, np.inf], (n, 1)) if joint_limits is None else np.asarray(
            joint_limits, dtype=float)
        if limits.shape != (n, 2) or np.any(np.isnan(limits)):
            raise ValueError(f"joint_limits: expected {n} pairs [lo, hi], got {limits.tolist()}")
        for i, joint in enumerate(names):
            where = f"joint {joint!r} (index {i})"
            norm = np.linalg.norm(axes[i])
            if norm < 1e-12:
                raise ValueError(f"{where}: axis must be nonzero, got {axes[i].tolist()}")
            axes[i] = axes[i] / norm
            if not np.allclose(rot[i] @ rot[i].T, np.eye(3), atol=1e-6) or np.linalg.det(rot[i]) < 0:
                raise ValueError(f"{where}: origin_rot is not a rotation matrix")
            if masses[i] < 0:
                raise ValueError(f"link of {where}: mass must be non-negative, got {masses[i]}")
            if not np.allclose(inertia[i], inertia[i].T, atol=1e-9) or \
                    np.min(np.linalg.eigvalsh(inertia[i])) < -1e-9:
                raise ValueError(f"link of {where}: inertia must be symmetric positive "
                                 "semi-definite")
            if limits[i, 0] >= limits[i, 1]:
                raise ValueError(f"{where}: joint limits need lo < hi, got {limits[i].tolist()}")
        base_mass = float(base_mass)
        if not np.isfinite(base_mass) or base_mass < 0:
            raise ValueError(f"base_mass: must be finite and non-negative, got {base_mass}")
        if masses.sum() <= 0:
            raise ValueError("link_masses: at least one link must have positive mass")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: must be a non-empty string, got {name!r}")
        return cls(*(jnp.asarray(a) for a in (origin_xyz, rot, axes, masses, coms, inertia,
                                              limits, _array("tip_xyz", tip_xyz, (3,)),
                                              base_mass, _array("base_com", base_com, (3,)),
                                              _array("tip_force", tip_force, (3,)),
                                              _array("external_moment", external_moment, (3,)))),
                   name=name, joint_names=names)


jax.tree_util.register_dataclass(
    SpatialChain, data_fields=["origin_xyz", "origin_rot", "axes", "link_masses", "link_coms",
                               "link_inertias", "joint_limits", "tip_xyz", "base_mass",
                               "base_com", "tip_force", "external_moment"],
    meta_fields=["name", "joint_names"])


def _array(field, value, shape):
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected numbers, got {value!r}") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise ValueError(f"{field}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: values must be finite")
    return arr


def without_limits(chain: SpatialChain) -> SpatialChain:
    """The same chain with every joint unbounded: the solvers then ignore the joint limits
    e.g. to measure what the limits cost."""
    unbounded = jnp.array([-jnp.inf, jnp.inf], chain.joint_limits.dtype)
    return dataclasses.replace(chain, joint_limits=jnp.broadcast_to(unbounded,
                                                                    chain.joint_limits.shape))
