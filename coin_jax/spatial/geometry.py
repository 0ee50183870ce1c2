"""Geometry of the spatial warm start (paper II.F, Fig 7): the COIN centre, training-ray
directions, and the yaw + pitch turn of a posture onto a target's direction.

A target P lies on a sphere of radius R = |P - c| about the COIN centre c, where the first
joint's vertical (yaw) axis meets the second joint's horizontal (pitch) axis. A training
posture at R is turned onto P's direction through those two joints: the pitch turn is solved
exactly on the tip's pitch circle, then the yaw sets the azimuth.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from .chain import SpatialChain
from .problem import axis_rotation, forward_kinematics

UP = np.array([0.0, 1.0, 0.0])
X_AXIS = np.array([[1.0, 0.0, 0.0]])  # the paper's single training ray, (1, 3)
# tolerances of the COIN-centre tests: URDF files round their numbers (rpy 1.5708 for pi/2
# tilts an axis by 4e-6 rad; offsets are given to 0.1 mm or finer)
AXIS_TOL = 1e-4    # rad: a yaw axis this close to vertical, a pitch axis to horizontal
OFFSET_TOL = 1e-5  # m: pitch and yaw axes that miss by at most this meet
DEFAULT_ELEVATIONS = 5   # training grid, chosen by measurement (spatial.coin)
DEFAULT_AZIMUTHS = 8


def coin_centre(chain: SpatialChain) -> np.ndarray:
    """Where joint 1's vertical (yaw) axis meets joint 2's horizontal (pitch) axis, at q = 0:
    the point of the yaw axis nearest to the pitch axis.

    Axes within AXIS_TOL of vertical and horizontal that miss by at most OFFSET_TOL count
    (URDF files round their numbers; the warm start turns about the actual axes, so a tilt
    that small costs Newton an iteration). Raises ValueError for a chain without this pair:
    the yaw + pitch warm start of Fig 7 needs both axes through one fixed point (such chains
    train an atlas instead, `spatial.train`)."""
    o = np.asarray(chain.origin_xyz)
    rot, axes = np.asarray(chain.origin_rot), np.asarray(chain.axes)
    yaw = rot[0] @ axes[0]
    pitch = rot[0] @ rot[1] @ axes[1]
    name = chain.joint_names
    if np.linalg.norm(np.cross(yaw, UP)) > AXIS_TOL:
        raise ValueError(f"spatial COIN needs a vertical (y) yaw axis at joint {name[0]!r}, "
                         f"got {yaw.round(6).tolist()}")
    if abs(pitch @ UP) > AXIS_TOL:
        raise ValueError(f"spatial COIN needs a horizontal pitch axis at joint {name[1]!r} "
                         f"after the yaw joint, got {pitch.round(6).tolist()}")
    p1 = o[0] + rot[0] @ o[1]
    # o0 + s yaw nearest to p1 + t pitch (the axes are nearly normal: well conditioned)
    (s, t), *_ = np.linalg.lstsq(np.stack([yaw, -pitch], 1), p1 - o[0], rcond=None)
    centre = o[0] + s * yaw
    miss = np.linalg.norm(centre - p1 - t * pitch)
    if miss > OFFSET_TOL:
        raise ValueError(f"spatial COIN needs the pitch axis of joint {name[1]!r} to meet the "
                         f"yaw axis of joint {name[0]!r}; they miss by {miss:.3g} m")
    return centre


def has_coin_centre(chain: SpatialChain) -> bool:
    """Whether `coin_centre` finds one (the chain can train rays)."""
    try:
        coin_centre(chain)
    except ValueError:
        return False
    return True


def direction(elevation, azimuth):
    """Unit vector with this elevation (beta, from the horizontal) and azimuth
    (gamma = atan2(z, x)), the angles of Fig 7. Broadcasts."""
    return np.stack([np.cos(elevation) * np.cos(azimuth), np.sin(elevation) + 0 * azimuth,
                     np.cos(elevation) * np.sin(azimuth)], -1)


def elevation_azimuth(u):
    """(beta, gamma) of vectors u (..., 3), of any length: the inverse of `direction`."""
    return jnp.arctan2(u[..., 1], jnp.hypot(u[..., 0], u[..., 2])), jnp.arctan2(u[..., 2],
                                                                                u[..., 0])


def direction_cell(elevation, azimuth, shape):
    """(row, column) of the cell holding a direction on a grid of shape (E, A): E equal bands
    of elevation over [-90, 90] deg, A of azimuth over [-180, 180] deg. Broadcasts."""
    rows, columns = shape
    row = jnp.floor((elevation / jnp.pi + 0.5) * rows).astype(jnp.int32)
    column = jnp.floor((azimuth / (2 * jnp.pi) + 0.5) * columns).astype(jnp.int32)
    return jnp.clip(row, 0, rows - 1), jnp.clip(column, 0, columns - 1)


def sphere_directions(n_elevations: int = DEFAULT_ELEVATIONS,
                      n_azimuths: int = DEFAULT_AZIMUTHS) -> np.ndarray:
    """Training ray directions (K, 3): rings at n_elevations elevations evenly over
    [-90, 90] deg (an odd count, so the horizon is one; the poles get one ray each), each
    ring with about n_azimuths cos(elevation) rays evenly in azimuth from 0, so rays are
    roughly evenly spaced on the sphere. Ray 0 is the x-axis; (1, 1) gives the paper's
    single ray."""
    if n_elevations < 1 or n_elevations % 2 == 0:
        raise ValueError(f"n_elevations: expected an odd count >= 1, got {n_elevations}")
    if n_azimuths < 1:
        raise ValueError(f"n_azimuths: expected >= 1, got {n_azimuths}")
    if n_elevations == 1:
        elevations = np.zeros(1)
    else:
        elevations = np.linspace(-np.pi / 2, np.pi / 2, n_elevations)
    elevations = elevations[np.argsort(np.abs(elevations), kind="stable")]  # horizon first
    rings = []
    for e in elevations:
        count = max(1, int(round(n_azimuths * np.cos(e))))
        rings.append(direction(e, 2 * np.pi * np.arange(count) / count))
    return np.concatenate(rings)


def check_directions(directions) -> np.ndarray:
    d = np.array(directions, dtype=float)
    if d.ndim != 2 or d.shape[1] != 3 or len(d) < 1:
        raise ValueError(f"directions: expected shape (K, 3), got {d.shape}")
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not np.all(np.isfinite(d)) or np.any(norm < 1e-12):
        raise ValueError("directions: every ray needs a finite nonzero direction")
    d = d / norm
    if not np.allclose(d[0], X_AXIS[0], atol=1e-12):
        raise ValueError(f"directions: ray 0 must be the x-axis [1, 0, 0], got {d[0].tolist()}")
    return d


class PitchCircle(NamedTuple):
    """The tip vector t (from the centre) of a posture and the circle the pitch joint turns it
    on: y(phi) = offset + radius cos(phi - phase), where phi is the pitch turn."""

    tip: jax.Array       # (3,) m
    pitch_axis: jax.Array  # (3,) joint 2's world axis
    yaw_axis: jax.Array  # (3,) joint 1's world axis
    offset: jax.Array    # () m
    radius: jax.Array    # () m
    phase: jax.Array     # () rad


def pitch_circle(chain: SpatialChain, centre, q, tip=None) -> PitchCircle:
    """Turning t about the pitch axis a (through the centre) by phi gives
    y(phi) = a_y (a.t) + cos(phi) (t_y - a_y (a.t)) + sin(phi) (a x t)_y (Rodrigues).
    `tip`: the tip's position where it is known without kinematics (a ray's training posture
    at R reaches centre + R d up to its fit's error); the two axes depend on q_1 alone."""
    yaw_axis = chain.origin_rot[0] @ chain.axes[0]
    a = chain.origin_rot[0] @ axis_rotation(chain.axes[0], q[0]) @ chain.origin_rot[1] \
        @ chain.axes[1]
    tip = (forward_kinematics(chain, q) if tip is None else tip) - centre
    along_y = a[1] * jnp.dot(a, tip)
    coef_cos, coef_sin = tip[1] - along_y, jnp.cross(a, tip)[1]
    return PitchCircle(tip, a, yaw_axis, along_y, jnp.hypot(coef_cos, coef_sin),
                       jnp.arctan2(coef_sin, coef_cos))


def turnable(circle: PitchCircle, elevation, slack: float = 1e-9):
    """Whether the pitch joint can give the tip this elevation exactly (the turn is exact)."""
    want = jnp.linalg.norm(circle.tip) * jnp.sin(elevation) - circle.offset
    return jnp.abs(want) <= circle.radius * (1 + slack)


def rotate_posture(chain: SpatialChain, centre, q, elevation, azimuth, over_the_top=False):
    """Turn posture q by the pitch joint (joint 2) and then the yaw joint (joint 1) so that its
    tip direction from the centre gets this elevation (beta) and azimuth (gamma), Fig 7.

    The pitch turn phi solves y(phi) = |t| sin(beta) on the pitch circle (`pitch_circle`);
    it has two roots: the direct one (the smaller turn) and the one `over_the_top` (the arm
    reaches back over the yaw axis, then yaws half a turn: pitch pi - beta for a horizontal
    training posture). The yaw joint then sets the azimuth without changing the elevation.
    Exact wherever `turnable`: the invariant a.t bounds the elevations yaw and pitch can
    reach (a posture reaching sideways along its pitch axis cannot be pitched up or down);
    beyond, the nearest reachable elevation."""
    circle = pitch_circle(chain, centre, q)
    want = jnp.linalg.norm(circle.tip) * jnp.sin(elevation) - circle.offset
    spread = jnp.arccos(jnp.clip(want / jnp.maximum(circle.radius, jnp.finfo(circle.radius.dtype).tiny), -1.0, 1.0))
    roots = wrap_angle(circle.phase + jnp.array([spread, -spread]))
    direct = jnp.argmin(jnp.abs(roots))
    pitch = roots[jnp.where(over_the_top, 1 - direct, direct)]
    turned = axis_rotation(circle.pitch_axis, pitch) @ circle.tip
    # a joint turning by +x about +y lowers atan2(z, x) by x
    yaw = -wrap_angle(azimuth - jnp.arctan2(turned[2], turned[0])) * jnp.sign(circle.yaw_axis[1])
    return q.at[1].add(pitch).at[0].add(yaw)


def pitch_reach(chain: SpatialChain) -> float:
    """Upper bound of the tip's distance from the pitch joint: the sum of the offsets beyond
    it (the training radii and random targets are fractions of it)."""
    return float(np.sum(np.linalg.norm(np.asarray(chain.origin_xyz)[2:], axis=-1))
                 + np.linalg.norm(np.asarray(chain.tip_xyz)))


def random_targets(chain: SpatialChain, n: int, seed: int = 0, band=(0.32, 0.93)):
    """n targets (n, 3) about the COIN centre: directions uniform on the sphere, radii
    uniform in volume over `band` times `pitch_reach`; NumPy, reproducible from `seed`.
    Targets near the band's outer end may lie beyond the arm's true reach (or its limits)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lo, hi = band[0] * pitch_reach(chain), band[1] * pitch_reach(chain)
    return coin_centre(chain) + np.cbrt(rng.uniform(lo ** 3, hi ** 3, n))[:, None] * d
