"""The support polygon of a mobile base and the stability margin over each of its edges
(eq 20 generalised from one tipping axis to every edge), and the smallest base move that
restores them (eq 21 generalised).

Frames as everywhere in coin_jax: y up, the floor is the plane y = `floor`; polygon vertices
are floor-plane points (x, z). A robot tips over an edge of its support polygon: the edge's
axis is the horizontal line through it, and the moment of a force F (kg-force; a weight of
m kg is -m y) applied at r tips the robot over edge e by

    T_e = ((r - p_e) x F) . (y x n_e)      (kg m; for a weight: m (r - p_e) . n_e),

n_e the edge's horizontal outward normal and p_e a point on it. The edge's margin is minus
the sum of T_e over every mass and load: positive while the robot stands. For a chain (base
folded in, load as `tip_force`) this is minus `spatial.tilting_moment` about
`edge_axes(polygon)[e]`, whose direction n_e x y makes that moment T_e (for the lateral
z-axis through the origin, the planar eta). All margins are positive exactly when the
centre of mass projects strictly inside the polygon (tested against Pinocchio's).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..spatial.problem import TippingAxis

UP = np.array([0.0, 1.0, 0.0])
CONVEXITY_TOL = 1e-9  # m^2: a turn smaller than this between two edges is no corner


class SupportPolygon(NamedTuple):
    """A convex support polygon on the floor: K vertices in boundary order and K edges,
    edge e running from vertex e to vertex e + 1 (mod K)."""

    vertices: jax.Array  # (K, 2) floor-plane points (x, z), m
    floor: jax.Array     # () height of the floor plane, m


def support_polygon(points, floor: float = 0.0, source: str = "support") -> SupportPolygon:
    """Validate a polygon given in boundary order (either sense): at least three finite
    points, strictly convex. ValueError naming `source` otherwise."""
    try:
        p = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{source}: expected [[x, z], ...] in metres, got {points!r}") from None
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"{source}: a support polygon needs at least three points [x, z], got "
                         f"shape {p.shape}")
    if not np.all(np.isfinite(p)) or not np.isfinite(floor):
        raise ValueError(f"{source}: the points and the floor height must be finite")
    edges = np.roll(p, -1, 0) - p
    turns = edges[:, 0] * np.roll(edges, -1, 0)[:, 1] - edges[:, 1] * np.roll(edges, -1, 0)[:, 0]
    if not (np.all(turns > CONVEXITY_TOL) or np.all(turns < -CONVEXITY_TOL)):
        raise ValueError(f"{source}: the points {p.round(4).tolist()} are not a strictly convex "
                         "polygon in boundary order")
    return SupportPolygon(jnp.asarray(p), jnp.asarray(float(floor)))


def convex_hull(points) -> np.ndarray:
    """The convex hull of floor-plane points (N, 2), in boundary order (monotone chain);
    e.g. of wheel and caster contacts given in any order."""
    p = sorted(map(tuple, np.asarray(points, dtype=float)))
    if len(p) < 3:
        return np.asarray(p)

    def turn(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for q in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], q) <= 0:
                out.pop()
            out.append(q)
        return out[:-1]
    return np.asarray(half(p) + half(p[::-1]))


def _outward_normals(vertices):
    """(K, 2) unit outward normals of the edges (x, z)."""
    edges = jnp.roll(vertices, -1, 0) - vertices
    normals = jnp.stack([edges[:, 1], -edges[:, 0]], -1)
    normals = normals / jnp.linalg.norm(normals, axis=1, keepdims=True)
    inward = jnp.mean(vertices, 0) - vertices  # the centroid lies inside a convex polygon
    return jnp.where(jnp.sum(normals * inward, 1, keepdims=True) > 0, -normals, normals)


def _to_3d(xz, y):
    return jnp.stack([xz[..., 0], jnp.broadcast_to(y, xz[..., 0].shape), xz[..., 1]], -1)


def edge_axes(polygon: SupportPolygon) -> TippingAxis:
    """The K tipping axes (stacked TippingAxis: point (K, 3), direction (K, 3)) whose
    `spatial.tilting_moment` is the moment T_e tipping the robot over edge e."""
    n = _to_3d(_outward_normals(polygon.vertices), 0.0)
    return TippingAxis(_to_3d(polygon.vertices, polygon.floor), jnp.cross(n, jnp.asarray(UP)))


def edge_moments(polygon: SupportPolygon, points, forces):
    """T_e of forces (..., N, 3) (kg-force) applied at points (..., N, 3): (..., K)."""
    axes = edge_axes(polygon)
    lever = points[..., None, :, :] - axes.point[:, None, :]          # (..., K, N, 3)
    up_cross_n = -axes.direction                                      # y x n = -(n x y)
    return jnp.sum(jnp.cross(lever, forces[..., None, :, :]) * up_cross_n[:, None, :], (-1, -2))


def weight_margins(polygon: SupportPolygon, masses, positions):
    """Margins (..., K) of weights alone: masses (..., N) kg at positions (..., N, 3)."""
    forces = -masses[..., None] * jnp.asarray(UP)
    return -edge_moments(polygon, positions, forces)


class Stability(NamedTuple):
    """Eq 20 over every edge."""

    margins: jax.Array   # (..., K) kg m, positive while the robot stands
    minimum: jax.Array   # (...,) the smallest margin
    critical: jax.Array  # (...,) int, the edge it belongs to


def stability(margins) -> Stability:
    return Stability(margins, jnp.min(margins, -1), jnp.argmin(margins, -1))


def margin_shift(load_force, polygon: SupportPolygon):
    """A (K, 2): how the margins change when the base moves by d = (dx, dz) in the floor plane
    while the object, and the load force F (3,) at it, stay where they are and the arm's
    moment is held fixed (eq 21's assumption): moving the base moves every edge by d, so the
    load's moment about edge e changes by ((-d) x F) . (y x n_e), and margins(d) =
    margins + A d."""
    normals = _to_3d(_outward_normals(polygon.vertices), 0.0)             # (K, 3)
    up_cross_n = jnp.cross(jnp.asarray(UP), normals)
    basis = jnp.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return jnp.stack([jnp.sum(jnp.cross(b, load_force) * up_cross_n, -1) for b in basis], -1)


def repositioning(margins, shift, delta_eta):
    """Eq 21 generalised: the smallest base move d (2,) in the floor plane (x, z) after which
    every margin is at least delta_eta, margins + shift d >= delta_eta (`margin_shift`).

    The 2-D problem min |d| s.t. margins + A d >= delta_eta is solved exactly by enumerating
    the active sets of at most two edges (K static). Where no move restores every margin
    (e.g. no load force) d is NaN. Jittable."""
    a = shift
    need = delta_eta - margins                                           # a @ d >= need
    k = margins.shape[-1]
    candidates = [jnp.zeros(2)]
    for e in range(k):  # one active edge: the projection onto a_e . d = need_e
        candidates.append(a[e] * need[e] / jnp.maximum(a[e] @ a[e], jnp.finfo(a.dtype).tiny))
    for e, f in itertools.combinations(range(k), 2):  # two active edges: their intersection
        m = jnp.stack([a[e], a[f]])
        det = jnp.linalg.det(m)
        safe = jnp.where(jnp.abs(det) > 1e-12, det, 1.0)
        sol = jnp.array([m[1, 1] * need[e] - m[0, 1] * need[f],
                         m[0, 0] * need[f] - m[1, 0] * need[e]]) / safe
        candidates.append(jnp.where(jnp.abs(det) > 1e-12, sol, jnp.nan))
    d = jnp.stack(candidates)                                            # (C, 2)
    feasible = jnp.all(d @ a.T >= need - 1e-9, -1) & jnp.all(jnp.isfinite(d), -1)
    norm = jnp.where(feasible, jnp.linalg.norm(d, axis=-1), jnp.inf)
    best = jnp.argmin(norm)
    return jnp.where(feasible[best], d[best], jnp.nan)
