"""Spatial presets: the 11-joint arm of Fig 7, a planar chain on a yaw turntable, and any
`PlanarArm` as a chain in the x-y plane."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .chain import SpatialChain


def turntable_chain(lengths, masses, height: float = 0.3, turntable_mass: float = 2.0,
                    name: str = "turntable") -> SpatialChain:
    """A planar pitch chain (links along x, pitch axes along z) on a yaw turntable whose
    vertical axis meets the first pitch axis at (0, height, 0), the COIN centre."""
    lengths, masses = np.asarray(lengths, float), np.asarray(masses, float)
    k = len(lengths)
    origins = np.concatenate([[[0, 0, 0], [0, height, 0]],
                              np.c_[lengths[:-1], np.zeros((k - 1, 2))]])
    coms = np.concatenate([[[0, 0, 0]], np.c_[lengths / 2, np.zeros((k, 2))]])
    axes = np.array([[0, 1, 0]] + [[0, 0, 1]] * k, float)
    return SpatialChain.create(origins, axes, np.r_[turntable_mass, masses], coms,
                               [lengths[-1], 0, 0], name=name)


def spatial11() -> SpatialChain:
    """The 11-joint arm of Fig 7 (our parameters; the paper gives none): a yaw turntable
    (2 kg, axis through the base origin), a shoulder pitch at 0.3 m height, then 9 joints along
    10 links of 0.35 ... 0.15 m (2.5 m reach), masses 3.0 ... 0.4 kg (18.6 kg with the
    turntable), COMs mid-link. Joints
    4, 7 and 10 bend sideways (axis along the link frame's y), the others pitch (z), so the arm
    can leave the vertical plane of its yaw angle."""
    lengths = np.array([0.35, 0.32, 0.30, 0.28, 0.26, 0.24, 0.22, 0.20, 0.18, 0.15])
    masses = np.array([3.0, 2.7, 2.4, 2.1, 1.8, 1.5, 1.2, 0.9, 0.6, 0.4])
    chain = turntable_chain(lengths, masses, name="spatial11")
    axes = np.asarray(chain.axes).copy()
    axes[[3, 6, 9]] = [0.0, 1.0, 0.0]
    return dataclasses.replace(chain, axes=jnp.asarray(axes))


_SPATIAL_PRESETS = {
    "spatial11": (spatial11, "Fig 7: 11-joint arm, yaw + pitch shoulder, 3 sideways joints, "
                             "2.5 m reach, 18.6 kg"),
    "turntable4": (lambda: turntable_chain([0.6, 0.5, 0.4], [5.0, 3.0, 2.0], name="turntable4"),
                   "yaw turntable under the planar3 arm: 1 yaw + 3 pitch joints"),
}


def spatial_presets() -> dict:
    """Preset name -> SpatialChain."""
    return {name: make() for name, (make, _) in _SPATIAL_PRESETS.items()}


def spatial_preset_descriptions() -> dict:
    return {name: text for name, (_, text) in _SPATIAL_PRESETS.items()}


def chain_from_planar(arm) -> SpatialChain:
    """A `PlanarArm` as a spatial chain in the x-y plane (joint axes z, relative angles):
    spatial q = relative angles theta, planar q = cumsum(theta)."""
    l = np.asarray(arm.link_lengths)
    origins = np.c_[np.r_[0.0, l[:-1]], np.zeros((arm.n, 2))]
    return SpatialChain.create(origins, np.tile([0.0, 0.0, 1.0], (arm.n, 1)),
                               np.asarray(arm.link_masses),
                               np.c_[np.asarray(arm.com_offsets), np.zeros((arm.n, 2))],
                               [l[-1], 0.0, 0.0], name=arm.name)
