"""Spatial COIN (Fig 7): training along the x-axis from the COIN centre and the yaw + pitch
warm start.

The warm start turns the x-axis training posture by a pitch beta and a yaw gamma about the
COIN centre, where the first joint's vertical (yaw) axis meets the second joint's horizontal
(pitch) axis; a chain without that pair cannot use it (`coin_centre`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics import wrap_angle
from ..multistart import best_candidate
from ..newton import Solution, SolverOptions, Status
from ..training import PolyFit, _find_jumps, _fit_segments, evaluate_fit
from .chain import SpatialChain
from .newton import MULTISTART_OPTIONS, _targets, multistart_solve, newton_solve
from .problem import (TippingAxis, axis_rotation, forward_kinematics, joint_axes_world,
                      lateral_axis, multiplier_estimate)

UP = np.array([0.0, 1.0, 0.0])
GEOMETRY_TOL = 1e-9  # relative tolerance of the yaw/pitch axis tests
SAME_ETA_TOL = 1e-6  # kg m: a continued sample this close to the multistart eta keeps the branch


def coin_centre(chain: SpatialChain) -> np.ndarray:
    """Where joint 1's vertical (yaw) axis meets joint 2's horizontal (pitch) axis, at q = 0.

    Raises ValueError for a chain without this pair: the yaw + pitch warm start of Fig 7
    needs both axes through one fixed point (use `multistart_solve` for such chains).
    """
    o = np.asarray(chain.origin_xyz)
    rot, axes = np.asarray(chain.origin_rot), np.asarray(chain.axes)
    yaw = rot[0] @ axes[0]
    pitch = rot[0] @ rot[1] @ axes[1]
    name = chain.joint_names
    tol = GEOMETRY_TOL * max(chain.reach, 1.0)
    if np.linalg.norm(np.cross(yaw, UP)) > GEOMETRY_TOL:
        raise ValueError(f"spatial COIN needs a vertical (y) yaw axis at joint {name[0]!r}, "
                         f"got {yaw.round(6).tolist()}")
    if abs(pitch @ UP) > GEOMETRY_TOL:
        raise ValueError(f"spatial COIN needs a horizontal pitch axis at joint {name[1]!r} "
                         f"after the yaw joint, got {pitch.round(6).tolist()}")
    p1 = o[0] + rot[0] @ o[1]
    offset = np.cross(UP, pitch)
    if abs((p1 - o[0]) @ offset) > tol:
        raise ValueError(f"spatial COIN needs the pitch axis of joint {name[1]!r} to meet the "
                         f"yaw axis of joint {name[0]!r}; they miss by "
                         f"{abs((p1 - o[0]) @ offset):.3g} m")
    return np.array([o[0, 0], p1[1], o[0, 2]])


def rotate_posture(chain: SpatialChain, centre, q, elevation, azimuth):
    """Turn posture q by the pitch joint (joint 2) and then the yaw joint (joint 1) so that its
    tip direction from the centre gets this elevation (beta, from the horizontal) and azimuth
    (gamma = atan2(Pz, Px), Fig 7). Exact when the pitch axis is perpendicular to the tip
    direction, as on the x-axis training postures."""
    tip = forward_kinematics(chain, q) - centre
    t = tip / jnp.linalg.norm(tip)
    axes = joint_axes_world(chain, q)
    pitch_sign = jnp.sign(jnp.cross(axes[1], t)[1])
    d_pitch = elevation - jnp.arctan2(t[1], jnp.hypot(t[0], t[2]))
    t = axis_rotation(axes[1], pitch_sign * d_pitch) @ t
    # a joint turning by +a about +y lowers atan2(z, x) by a
    d_yaw = -(azimuth - jnp.arctan2(t[2], t[0])) * jnp.sign(axes[0][1])
    return q.at[1].add(pitch_sign * d_pitch).at[0].add(d_yaw)


@dataclasses.dataclass(frozen=True)
class SpatialTable:
    """Global optima along the x-axis from the COIN centre and their piecewise fit."""

    chain: SpatialChain
    centre: np.ndarray   # (3,) COIN centre, m
    radii: np.ndarray    # (S,) m
    q: np.ndarray        # (S, n) joint angles, continuous along R
    lam: np.ndarray      # (S, 3)
    eta: np.ndarray      # (S,) kg m
    jumps: np.ndarray    # (S,) bool: sample k starts a new family
    fit: PolyFit         # sigma(R) = [q, lam]
    n_seeds: int


def spatial_train(chain: SpatialChain, radii=None, n_samples: int = 40, n_seeds: int = 128,
                  degree: int = 10, seed: int = 0) -> SpatialTable:
    """Train along the x-axis from the COIN centre (eq 19): multistart at every radius, then
    continuation (each sample warm-started from the previous one) keeps the branch wherever it
    reaches the multistart optimum; jumps split the piecewise fit (DESIGN.md facts 1-2).
    Outermost radii without a strict minimum (beyond the true reach) are dropped; a failure
    inside the range raises ValueError."""
    centre = coin_centre(chain)
    if radii is None:
        reach = float(np.sum(np.linalg.norm(np.asarray(chain.origin_xyz)[2:], axis=-1))
                      + np.linalg.norm(np.asarray(chain.tip_xyz)))
        radii = np.linspace(0.3 * reach, 0.95 * reach, n_samples)
    radii = np.asarray(radii, dtype=float)
    targets = centre + radii[:, None] * np.array([1.0, 0.0, 0.0])
    ref = multistart_solve(chain, targets, n_seeds=n_seeds, seed=seed)
    failed = np.flatnonzero(ref.status != Status.CONVERGED)
    # the reach bound is loose for arms with offsets: drop failing outermost samples
    keep = len(radii) if not failed.size else failed[0]
    if keep < 2 or np.any(ref.status[keep:] == Status.CONVERGED):
        raise ValueError(f"training: multistart found no strict minimum at R = "
                         f"{radii[failed].tolist()} m; raise n_seeds or narrow the radii")
    radii, targets = radii[:keep], targets[:keep]
    ref = Solution(*(x[:keep] for x in ref))
    q, lam, eta = ref.q.copy(), ref.lam.copy(), ref.eta.copy()
    solve = jax.jit(newton_solve, static_argnames="options")
    for k in range(1, len(radii)):
        cont = solve(chain, jnp.asarray(targets[k]), jnp.asarray(q[k - 1]), jnp.asarray(lam[k - 1]),
                     options=MULTISTART_OPTIONS)
        if int(cont.status) == Status.CONVERGED and float(cont.eta) <= eta[k] + SAME_ETA_TOL:
            q[k], lam[k], eta[k] = np.asarray(cont.q), np.asarray(cont.lam), float(cont.eta)
        q[k] = q[k - 1] + np.asarray(wrap_angle(q[k] - q[k - 1]))
    sigma = np.concatenate([q, lam], 1)
    starts = _find_jumps(sigma)
    bounds = [0, *starts, len(radii)]
    fit = _fit_segments(radii, sigma, [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:])],
                        degree)
    jumps = np.zeros(len(radii), bool)
    jumps[starts] = True
    return SpatialTable(chain, centre, radii, q, lam, eta, jumps,
                        PolyFit(*(jnp.asarray(a) for a in fit)), n_seeds)


def warm_starts(chain: SpatialChain, fit: PolyFit, centre, target, axis=None):
    """Fig 7 warm starts for one target (3,): the training posture at R = |P - c| pitched by
    beta and yawed by gamma, and the same posture turned over the top (pitch pi - beta, yaw
    gamma + pi); multipliers by least squares at each. q0 (2, n), lam0 (2, 3)."""
    d = target - centre
    radius = jnp.linalg.norm(d)
    beta = jnp.arctan2(d[1], jnp.hypot(d[0], d[2]))
    gamma = jnp.arctan2(d[2], d[0])
    q_train = evaluate_fit(fit, radius)[:chain.n]
    q0 = jnp.stack([rotate_posture(chain, centre, q_train, beta, gamma),
                    rotate_posture(chain, centre, q_train, jnp.pi - beta, gamma)])
    return q0, jax.vmap(multiplier_estimate, (None, 0, None))(chain, q0, axis)


def _coin_one(chain, fit, centre, target, options, axis):
    q0, lam0 = warm_starts(chain, fit, centre, target, axis)
    return jax.vmap(newton_solve, (None, None, 0, 0, None, None))(chain, target, q0, lam0,
                                                                  options, axis)


@jax.jit(static_argnames=("options",))
def _coin_batch(chain, fit, centre, targets, options, axis):
    sols = jax.vmap(_coin_one, (None, None, None, 0, None, None))(chain, fit, centre, targets,
                                                                  options, axis)
    return best_candidate(sols)


def spatial_coin_solve(table: SpatialTable, targets, options: SolverOptions = SolverOptions(),
                       axis: TippingAxis | None = None) -> Solution:
    """COIN for targets (T, 3) in the base frame, one jitted call: both warm starts of every
    target are solved in one batch and the lowest-eta converged strict minimum wins."""
    axis = lateral_axis() if axis is None else axis
    return _coin_batch(table.chain, table.fit, jnp.asarray(table.centre), _targets(targets),
                       options, axis)
