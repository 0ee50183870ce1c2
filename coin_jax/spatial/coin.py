"""Spatial COIN (paper II.F, Fig 7): training along rays from the COIN centre, the yaw + pitch
warm start, a multistart fallback and online table updates.

The paper trains along the x-axis only and turns that training posture by a pitch beta and a
yaw gamma about the COIN centre, where the first joint's vertical (yaw) axis meets the second
joint's horizontal (pitch) axis; a chain without that pair cannot use it (`coin_centre`).
One axis is not enough to be global: the tilting moment about the lateral axis is not
invariant under yaw, so the optimal posture changes with the target's azimuth as well as its
elevation (for the planar arm, DESIGN.md fact 3). The default therefore trains along K rays
on a grid of elevations and azimuths (`sphere_directions`; ray 0 is the x-axis, so the
paper's one-ray method stays available as `method="paper"` or one-ray training) and warm-
starts every target from its nearest rays; targets whose warm starts all fail get a small
multistart (`spatial_solve_with_fallback`), whose answers the table can remember
(`SpatialTable.with_extra_samples`).

Measured on spatial11 (2,000 random targets over the whole workspace, bench/spatial_global.py;
a 40-radius x 128-seed table; share reaching the 32-seed multistart optimum, no fallback):
the paper's x-axis ray turned directly and over the top reaches 97.35 %. With the default
22 rays (`sphere_directions(5, 8)`): the nearest ray, both turns, 98.75 %; the 2 nearest,
both turns, 99.90 %; the 3 nearest, direct turn only, 99.70 % (6 nearest: 99.95 %); the 3
nearest with both turns (6 candidates, the default) 100 %, median 8 Newton iterations, at
about twice the cost of 3 candidates. On 600 targets (24 x 64 tables, rays ranked by angle
alone) 6 rays (`sphere_directions(3, 4)`) with the 3 nearest and both turns also reached
100 %, but direct turns only 99.67 % (22 rays: 100 %), in a median 9 iterations against 6:
more rays mainly buy margin and fewer iterations; training cost grows with K.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..coin import as_numpy, retry_failures
from ..kinematics import wrap_angle
from ..multistart import best_candidate
from ..newton import Solution, SolverOptions, Status
from ..training import PolyFit, _find_jumps, _fit_segments, _pad_segments, evaluate_fit
from .chain import SpatialChain
from .newton import MULTISTART_OPTIONS, _targets, multistart_solve, newton_solve
from .problem import TippingAxis, axis_rotation, joint_frames, lateral_axis, multiplier_estimate

UP = np.array([0.0, 1.0, 0.0])
X_AXIS = np.array([[1.0, 0.0, 0.0]])  # the paper's single training ray, (1, 3)
GEOMETRY_TOL = 1e-9  # relative tolerance of the yaw/pitch axis tests
SAME_ETA_TOL = 1e-6  # kg m: a continued sample this close to the multistart eta keeps the branch
METHODS = ("coin", "paper")
DEFAULT_ELEVATIONS = 5   # training grid, chosen by measurement (module doc)
DEFAULT_AZIMUTHS = 8
DEFAULT_CANDIDATES = 3   # nearest rays tried per target, each turned directly and over the top
DEFAULT_FALLBACK_SEEDS = 32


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


def direction(elevation, azimuth):
    """Unit vector with this elevation (beta, from the horizontal) and azimuth
    (gamma = atan2(z, x)), the angles of Fig 7. Broadcasts."""
    return np.stack([np.cos(elevation) * np.cos(azimuth), np.sin(elevation) + 0 * azimuth,
                     np.cos(elevation) * np.sin(azimuth)], -1)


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


def _check_directions(directions) -> np.ndarray:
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


def pitch_circle(chain: SpatialChain, centre, q) -> PitchCircle:
    """Turning t about the pitch axis a (through the centre) by phi gives
    y(phi) = a_y (a.t) + cos(phi) (t_y - a_y (a.t)) + sin(phi) (a x t)_y (Rodrigues)."""
    rots, origins = joint_frames(chain, q)
    tip = origins[-1] + rots[-1] @ chain.tip_xyz - centre
    axes = jnp.einsum("nij,nj->ni", rots[:2], chain.axes[:2])
    a = axes[1]
    along_y = a[1] * jnp.dot(a, tip)
    coef_cos, coef_sin = tip[1] - along_y, jnp.cross(a, tip)[1]
    return PitchCircle(tip, a, axes[0], along_y, jnp.hypot(coef_cos, coef_sin),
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


class RayFit(NamedTuple):
    """What the jitted warm start reads from a `SpatialTable` (one pytree of arrays)."""

    fits: PolyFit               # sigma_k(R) = [q, lam] per ray, leading axis K
    directions: jax.Array       # (K, 3) unit ray directions
    extra_targets: jax.Array    # (E, 3) targets the fallback solved
    extra_q: jax.Array          # (E, n)
    extra_lam: jax.Array        # (E, 3)


@dataclasses.dataclass(frozen=True)
class SpatialTable:
    """Global optima along K rays from the COIN centre and their piecewise fits.

    Ray k points along directions[k] (ray 0: the x-axis, the paper's training axis); samples
    without a strict minimum have NaN eta and are left out of the fit. The extra samples are
    answers the fallback found online (`with_extra_samples`)."""

    chain: SpatialChain
    centre: np.ndarray   # (3,) COIN centre, m
    radii: np.ndarray    # (S,) m, the same on every ray
    q: np.ndarray        # (K, S, n) joint angles, continuous along R on each ray
    lam: np.ndarray      # (K, S, 3)
    eta: np.ndarray      # (K, S) kg m; NaN: no strict minimum found
    jumps: np.ndarray    # (K, S) bool: sample s starts a new family on ray k
    fits: PolyFit        # sigma_k(R) = [q, lam], leading axis K
    n_seeds: int
    directions: np.ndarray = dataclasses.field(default_factory=lambda: X_AXIS.copy())  # (K, 3)
    extra_targets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    extra_q: np.ndarray | None = None  # (E, n); None: no extra samples
    extra_lam: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self):
        if self.extra_q is None:
            object.__setattr__(self, "extra_q", np.zeros((0, self.chain.n)))

    @property
    def fit(self) -> RayFit:
        """The warm start's data as one pytree (what `warm_starts` and `_coin_batch` take)."""
        return RayFit(PolyFit(*(jnp.asarray(a) for a in self.fits)),
                      jnp.asarray(self.directions), jnp.asarray(self.extra_targets),
                      jnp.asarray(self.extra_q), jnp.asarray(self.extra_lam))

    def paper_fit(self) -> RayFit:
        """Ray 0 alone and no extra samples: the paper's one-axis warm start."""
        rays = self.fit
        return RayFit(PolyFit(*(a[:1] for a in rays.fits)), rays.directions[:1],
                      rays.extra_targets[:0], rays.extra_q[:0], rays.extra_lam[:0])

    def with_extra_samples(self, targets, q, lam) -> "SpatialTable":
        """A table that also remembers these solved targets (T, 3), postures (T, n) and
        multipliers (T, 3): a later query is also warm-started from its nearest one (the
        paper's future work: update the training data online where the warm start failed)."""
        targets, q, lam = (np.asarray(a, dtype=float) for a in (targets, q, lam))
        if targets.ndim != 2 or targets.shape[1] != 3 or q.shape != (len(targets), self.chain.n) \
                or lam.shape != (len(targets), 3):
            raise ValueError(f"extra samples: expected targets (T, 3), q (T, {self.chain.n}), "
                             f"lam (T, 3), got {targets.shape}, {q.shape}, {lam.shape}")
        return dataclasses.replace(
            self, extra_targets=np.concatenate([self.extra_targets, targets]),
            extra_q=np.concatenate([self.extra_q, q]),
            extra_lam=np.concatenate([self.extra_lam, lam]))


def default_radii(chain: SpatialChain, n_samples: int) -> np.ndarray:
    """30 %..95 % of the reach bound from the pitch joint (the fully stretched and folded
    arms are singular)."""
    reach = float(np.sum(np.linalg.norm(np.asarray(chain.origin_xyz)[2:], axis=-1))
                  + np.linalg.norm(np.asarray(chain.tip_xyz)))
    return np.linspace(0.3 * reach, 0.95 * reach, n_samples)


def _global_search(chain, targets, n_seeds, seed, progress):
    """Multistart of targets (K, S, 3) in one batched call, or ray by ray with a progress bar
    on stderr (every task uses the same seed stream, so both give the same answers)."""
    k, s, _ = targets.shape
    if not progress:
        return multistart_solve(chain, targets.reshape(k * s, 3), n_seeds=n_seeds, seed=seed)
    from tqdm import tqdm
    parts = [multistart_solve(chain, t, n_seeds=n_seeds, seed=seed)
             for t in tqdm(targets, desc="training rays", unit="ray")]
    return Solution(*(np.concatenate(x) for x in zip(*parts)))


@jax.jit(static_argnames="options")
def _newton_rays(chain, targets, q0, lam0, options):
    return jax.vmap(newton_solve, (None, 0, 0, 0, None))(chain, targets, q0, lam0, options)


def _continue_rays(chain, targets, found, q, lam, eta):
    """Continuation along every ray at once (each sample warm-started from the ray's previous
    found one): it keeps the branch wherever it reaches the multistart optimum (DESIGN.md
    fact 1); angles are unwrapped along each ray. Arrays (K, S, ...), updated copies."""
    q, lam, eta = q.copy(), lam.copy(), eta.copy()
    free = ~np.any(np.isfinite(np.asarray(chain.joint_limits)), axis=1)  # (n,) unbounded joints
    k_rays = np.arange(len(targets))
    prev = np.where(found[:, 0], 0, -1)
    for s in range(1, targets.shape[1]):
        go = found[:, s] & (prev >= 0)
        p = np.maximum(prev, 0)
        cont = _newton_rays(chain, jnp.asarray(targets[:, s]), jnp.asarray(q[k_rays, p]),
                            jnp.asarray(lam[k_rays, p]), MULTISTART_OPTIONS)
        take = go & (np.asarray(cont.status) == Status.CONVERGED) & \
            (np.asarray(cont.eta) <= eta[:, s] + SAME_ETA_TOL)
        q[take, s], lam[take, s], eta[take, s] = (np.asarray(x)[take] for x in
                                                  (cont.q, cont.lam, cont.eta))
        # unwrap the unbounded joints only: limited ones are returned within their limits
        step = np.asarray(wrap_angle(q[go, s] - q[go, p[go]]))
        q[go, s] = np.where(free, q[go, p[go]] + step, q[go, s])
        prev = np.where(found[:, s], s, prev)
    return q, lam, eta


def _fit_ray(radii, q, lam, degree):
    """Piecewise fit of one ray's found samples (eq 19), split where sigma jumps (DESIGN.md
    fact 2). Returns the fit and the starts of the families (indices into the samples)."""
    sigma = np.concatenate([q, lam], 1)
    starts = _find_jumps(sigma)
    bounds = [0, *starts, len(radii)]
    fit = _fit_segments(radii, sigma, [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:])],
                        degree)
    return fit, starts


def spatial_train(chain: SpatialChain, radii=None, n_samples: int = 40, n_seeds: int = 128,
                  degree: int = 10, seed: int = 0, directions=None,
                  progress: bool = False) -> SpatialTable:
    """Train along rays from the COIN centre (eq 19): multistart at every radius of every ray
    (one batched call), then continuation along each ray keeps the branch wherever it reaches
    the multistart optimum; jumps split each ray's piecewise fit (DESIGN.md facts 1-2).

    directions: (K, 3), ray 0 the x-axis; default `sphere_directions()` (22 rays);
    `X_AXIS` is the paper's single ray. Outermost radii where no ray has a strict minimum
    (beyond the true reach) are dropped, as are rays other than ray 0 with fewer than two
    minima; ValueError if the x-axis has fewer than two. `progress` shows a bar on stderr."""
    centre = coin_centre(chain)
    directions = sphere_directions() if directions is None else _check_directions(directions)
    radii = default_radii(chain, n_samples) if radii is None else np.asarray(radii, dtype=float)
    if radii.ndim != 1 or len(radii) < 2 or not np.all(np.isfinite(radii)) or radii[0] <= 0 \
            or np.any(np.diff(radii) <= 0):
        raise ValueError(f"radii: expected at least 2 increasing positive radii, got {radii}")
    targets = centre + radii[None, :, None] * directions[:, None, :]
    ref = _global_search(chain, targets, n_seeds, seed, progress)
    shape = targets.shape[:2]
    found = (ref.status == Status.CONVERGED).reshape(shape)
    if found[0].sum() < 2:
        raise ValueError(f"training: multistart found a strict minimum at only "
                         f"{int(found[0].sum())} of {len(radii)} radii on the x-axis; raise "
                         "n_seeds or narrow the radii")
    rays = np.flatnonzero(found.sum(1) >= 2)
    # the reach bound is loose for arms with offsets: drop radii no ray could use
    keep = int(np.max(np.flatnonzero(found[rays].any(0)))) + 1
    found, targets = found[rays, :keep], targets[rays, :keep]
    q, lam, eta = (np.asarray(x).reshape(*shape, -1)[rays, :keep]
                   for x in (ref.q, ref.lam, ref.eta))
    q, lam, eta = _continue_rays(chain, targets, found, q, lam, eta[..., 0])
    q[~found], lam[~found], eta[~found] = np.nan, np.nan, np.nan
    radii = radii[:keep]
    fits, jumps = [], np.zeros(found.shape, bool)
    for k in range(len(rays)):
        ok = np.flatnonzero(found[k])
        fit, starts = _fit_ray(radii[ok], q[k, ok], lam[k, ok], degree)
        fits.append(fit)
        jumps[k, ok[starts]] = True
    k_max = max(len(f.center) for f in fits)
    stacked = PolyFit(*(np.stack(a) for a in zip(*(_pad_segments(f, k_max) for f in fits))))
    return SpatialTable(chain, centre, radii, q, lam, eta, jumps, stacked, n_seeds,
                        directions[rays])


def warm_starts(chain: SpatialChain, fit: RayFit, centre, target, axis=None,
                n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool = True):
    """Fig 7 warm starts for one target (3,), q0 (C, n) and lam0 (C, 3) by least squares.

    The training postures at R = |P - c| of the n_candidates rays nearest to the target's
    direction (by angle), each turned onto it (`rotate_posture`), directly and, with
    `over_the_top`, also over the top; rays whose posture the turn cannot put exactly on the
    target's direction (`turnable`) rank after all others. With extra samples also the
    nearest one (by distance), turned onto the target's direction.
    C = min(n_candidates, K) (twice that over the top), + 1 with extra samples."""
    d = target - centre
    radius = jnp.linalg.norm(d)
    u = d / jnp.maximum(radius, jnp.finfo(radius.dtype).tiny)
    beta = jnp.arctan2(u[1], jnp.hypot(u[0], u[2]))
    gamma = jnp.arctan2(u[2], u[0])
    n_rays = min(n_candidates, fit.directions.shape[0])
    q_rays = jax.vmap(lambda k: evaluate_fit(fit.fits, radius, k)[:chain.n])(
        jnp.arange(fit.directions.shape[0]))
    exact = jax.vmap(lambda q: turnable(pitch_circle(chain, centre, q), beta))(q_rays)
    # cos(angle) is in [-1, 1]: rays whose turn is exact rank before all others
    nearest = jax.lax.top_k(fit.directions @ u + 3.0 * exact, n_rays)[1]
    q_train = q_rays[nearest]
    turn = jax.vmap(rotate_posture, (None, None, 0, None, None, None))
    q0 = [turn(chain, centre, q_train, beta, gamma, flip)
          for flip in ((False, True) if over_the_top else (False,))]
    if fit.extra_targets.shape[0]:
        e = jnp.argmin(jnp.linalg.norm(fit.extra_targets - target, axis=-1))
        q0.append(rotate_posture(chain, centre, fit.extra_q[e], beta, gamma)[None])
    q0 = jnp.concatenate(q0)
    return q0, jax.vmap(multiplier_estimate, (None, 0, None))(chain, q0, axis)


@jax.jit(static_argnames=("options", "n_candidates", "over_the_top"))
def _coin_batch(chain, fit: RayFit, centre, targets, options, axis,
                n_candidates: int = DEFAULT_CANDIDATES, over_the_top: bool = True):
    """Every candidate of every target (T, 3) as one flat vmapped Newton batch, then the
    lowest-eta converged strict minimum per target (`best_candidate`)."""
    q0, lam0 = jax.vmap(warm_starts, (None, None, None, 0, None, None, None))(
        chain, fit, centre, targets, axis, n_candidates, over_the_top)
    t, c, n = q0.shape
    flat = jax.vmap(newton_solve, (None, 0, 0, 0, None, None))(
        chain, jnp.repeat(targets, c, 0), q0.reshape(t * c, n), lam0.reshape(t * c, 3),
        options, axis)
    return best_candidate(jax.tree_util.tree_map(lambda x: x.reshape(t, c, *x.shape[1:]), flat))


def spatial_coin_solve(table: SpatialTable, targets, options: SolverOptions = SolverOptions(),
                       axis: TippingAxis | None = None, method: str = "coin",
                       n_candidates: int = DEFAULT_CANDIDATES,
                       over_the_top: bool = True) -> Solution:
    """COIN for targets (T, 3) in the base frame, one jitted call.

    coin (default): the n_candidates nearest rays (and the nearest extra sample) of every
        target, each turned directly and (`over_the_top`) over the top, all in one batch; the
        lowest-eta converged strict minimum wins.
    paper: the x-axis ray alone (Fig 7's warm start), turned directly and over the top."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if n_candidates < 1:
        raise ValueError(f"n_candidates: expected >= 1, got {n_candidates}")
    axis = lateral_axis() if axis is None else axis
    paper = method == "paper"
    return _coin_batch(table.chain, table.paper_fit() if paper else table.fit,
                       jnp.asarray(table.centre), _targets(targets), options, axis,
                       1 if paper else n_candidates, paper or over_the_top)


def spatial_solve_with_fallback(table: SpatialTable, targets,
                                options: SolverOptions = SolverOptions(),
                                axis: TippingAxis | None = None, method: str = "coin",
                                n_candidates: int = DEFAULT_CANDIDATES,
                                fallback_seeds: int = DEFAULT_FALLBACK_SEEDS, seed: int = 0,
                                over_the_top: bool = True):
    """COIN, then a small multistart (II.E) on the compacted batch of the targets whose
    candidates all failed (DESIGN.md fact 7); unreachable or non-finite targets are not
    retried. Returns the merged `Solution` (NumPy arrays) and the `coin.SolvePath` per task;
    store the fallback's answers with `SpatialTable.with_extra_samples`."""
    targets = np.asarray(_targets(targets))
    sol = as_numpy(spatial_coin_solve(table, targets, options, axis, method, n_candidates,
                                      over_the_top))
    path = retry_failures(sol, targets, lambda t: multistart_solve(
        table.chain, t, n_seeds=fallback_seeds, seed=seed, axis=axis))
    return sol, path
