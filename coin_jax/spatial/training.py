"""Spatial training (eq 19) and the `SpatialTable`, of one of two kinds:

rays: global optima along rays from the COIN centre and their piecewise fits. The paper trains
    one posture along the x-axis; the default trains K rays on a grid of elevations and
    azimuths (`geometry.sphere_directions`; ray 0 is the x-axis, so the paper's one-ray method
    stays available): a multistart at every radius of every ray, then continuation along each
    ray keeps the branch wherever it reaches the multistart optimum, and jumps split each
    ray's piecewise fit (`core.fits`).
atlas: global optima at sample targets covering the reachable workspace (`atlas`), for chains
    without a COIN centre or with joint limits, where turning a posture about the centre
    leaves the limits or the basin: on the Franka Panda within its limits a 22-ray table
    reached the 512-seed optimum on 78 % of random targets (bench/spatial_global.py), the
    atlas on 99.5 % (bench/urdf_arms.py).
`train` picks the kind (`default_kind`); both kinds warm-start from their nearest samples too.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from ..core.fits import PolyFit, fit_piecewise, stack_fits
from ..core.solution import MULTISTART_OPTIONS, Status
from ..core.table_file import load_table, register, save_table
from .atlas import refine, sample_targets
from .chain import SpatialChain
from .geometry import (X_AXIS, check_directions, coin_centre, has_coin_centre, pitch_reach,
                       sphere_directions)
from .newton import floor_array, multistart_solve, newton_solve
from .problem import lateral_axis
from .top_map import CELLS, MAP_TARGETS, learn_top_cells

SAME_ETA_TOL = 1e-6  # kg m: a continued sample this close to the multistart eta keeps the branch
KINDS = ("rays", "atlas")
# (n_samples, n_seeds) of `train`: samples per ray, or atlas samples in all. The atlas's
# neighbour rounds make up for its few seeds (module doc of `atlas`); 2048 samples train the
# 7-joint Panda in about a minute on 2 shared cores (bench/urdf_arms.py, docs/urdf.md). On
# spatial11's and turntable4's default rays at least 35 of 128 seeds reached each kept
# sample's optimum, so 64 miss one with a chance of about 1e-9 per sample, with half the
# multistart's lanes (training 0.60x; bench/training_seeds.py, docs/spatial.md)
DEFAULTS = {"rays": (40, 64), "atlas": (2048, 32)}
ATLAS_NEIGHBOURS = 8  # nearest samples each atlas sample is solved again from, per round


class WarmStartData(NamedTuple):
    """What the jitted warm start reads from a `SpatialTable` (one pytree of arrays)."""

    fits: PolyFit               # sigma_k(R) = [q, lam] per ray, leading axis K (K = 0: atlas)
    directions: jax.Array       # (K, 3) unit ray directions
    samples: jax.Array          # (S, 3) every solved target: ray samples, atlas, extra samples
    sample_q: jax.Array         # (S, n) their optima
    sample_lam: jax.Array       # (S, 3)
    top_cells: jax.Array        # (E, A) bool: directions whose over-the-top turn is tried


@register(SpatialChain)
@dataclasses.dataclass(frozen=True)
class SpatialTable:
    """Global optima along K rays from the COIN centre and their piecewise fits (kind
    "rays"), or at A sample targets over the workspace (kind "atlas", no rays: K = 0).

    Ray k points along directions[k] (ray 0: the x-axis, the paper's training axis); samples
    without a strict minimum have NaN eta and are left out of the fit. The extra samples are
    answers the fallback found online (`with_extra_samples`). A table trained with a floor
    keeps its joint origins above it, and COIN solves above it too (`floor`)."""

    KIND: ClassVar[str] = "spatial"
    arm: SpatialChain
    centre: np.ndarray   # (3,) COIN centre (atlas: joint 1's position), m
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
    kind: str = "rays"   # "rays" | "atlas"
    atlas_targets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    atlas_q: np.ndarray | None = None  # (A, n); None: no atlas
    atlas_lam: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    atlas_eta: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    floor: float | None = None  # height y every joint origin was kept above; None: no floor
    # (E, A) bool, target directions (elevation x azimuth cells about the centre) where COIN
    # also tries the over-the-top turn (`top_map`); None: everywhere
    top_cells: np.ndarray | None = None

    def __post_init__(self):
        for field in ("extra_q", "atlas_q"):
            if getattr(self, field) is None:
                object.__setattr__(self, field, np.zeros((0, self.arm.n)))

    @functools.cached_property
    def device(self) -> WarmStartData:
        """The warm start's data as one pytree of device arrays (what `coin.warm_starts`
        takes), converted once per table, not per call; built eagerly even when first asked
        for inside a traced function, so no tracer is cached. Its samples are every solved
        target of the table: the found ray samples, the atlas and the extra samples."""
        found = np.isfinite(np.asarray(self.eta))
        rays = (np.asarray(self.centre) + np.asarray(self.radii)[None, :, None]
                * np.asarray(self.directions)[:, None, :])[found]
        parts = [(rays, np.asarray(self.q)[found], np.asarray(self.lam)[found]),
                 (self.atlas_targets, self.atlas_q, self.atlas_lam),
                 (self.extra_targets, self.extra_q, self.extra_lam)]
        # no map: every cell of the map's shape, so that both share one compiled program
        top = np.ones(CELLS, bool) if self.top_cells is None else self.top_cells
        with jax.ensure_compile_time_eval():
            return WarmStartData(PolyFit(*(jnp.asarray(a) for a in self.fits)),
                                 jnp.asarray(self.directions),
                                 *(jnp.asarray(np.concatenate([np.asarray(p[i]) for p in parts]))
                                   for i in range(3)), jnp.asarray(top))

    def paper_fit(self) -> WarmStartData:
        """Ray 0 alone and no samples: the paper's one-axis warm start (ray tables only)."""
        if self.kind != "rays":
            raise ValueError("method paper: needs a table of kind 'rays' (the paper's "
                             "training axis); this one is an atlas")
        data = self.device
        return WarmStartData(PolyFit(*(a[:1] for a in data.fits)), data.directions[:1],
                             data.samples[:0], data.sample_q[:0], data.sample_lam[:0],
                             jnp.ones_like(data.top_cells))

    def describe(self) -> str:
        """One line on what the table holds (the CLI prints it)."""
        floor = "" if self.floor is None else f", joints above the floor y = {self.floor:g} m"
        if self.kind == "atlas":
            return (f"an atlas of {len(self.atlas_eta)} optimal postures ({self.n_seeds} "
                    f"seeds each, then neighbour rounds) over the workspace{floor}")
        residual = float(np.max(np.asarray(self.fits.residual)[..., :self.arm.n]))
        top = "over the top everywhere" if self.top_cells is None else \
            f"over the top in {int(np.sum(self.top_cells))} of {np.size(self.top_cells)} cells"
        return (f"{len(self.radii)} samples x {self.n_seeds} seeds on {len(self.directions)} "
                f"rays from the COIN centre {np.round(self.centre, 4).tolist()}, "
                f"R = {self.radii[0]:.3f}...{self.radii[-1]:.3f} m, {int(np.sum(self.jumps))} "
                f"family jumps{floor}; max fit residual q {residual:.2e} rad; {top}")

    def with_extra_samples(self, targets, q, lam) -> "SpatialTable":
        """A table that also remembers these solved targets (T, 3), postures (T, n) and
        multipliers (T, 3): a later query is also warm-started from its nearest one (the
        paper's future work: update the training data online where the warm start failed)."""
        targets, q, lam = (np.asarray(a, dtype=float) for a in (targets, q, lam))
        if targets.ndim != 2 or targets.shape[1] != 3 or q.shape != (len(targets), self.arm.n) \
                or lam.shape != (len(targets), 3):
            raise ValueError(f"extra samples: expected targets (T, 3), q (T, {self.arm.n}), "
                             f"lam (T, 3), got {targets.shape}, {q.shape}, {lam.shape}")
        return dataclasses.replace(
            self, extra_targets=np.concatenate([self.extra_targets, targets]),
            extra_q=np.concatenate([self.extra_q, q]),
            extra_lam=np.concatenate([self.extra_lam, lam]))

    def save(self, path: str | Path) -> None:
        """Write a versioned .npz atomically (`core.table_file`)."""
        save_table(self, path)

    @classmethod
    def load(cls, path: str | Path, arm: SpatialChain | None = None) -> "SpatialTable":
        """Read a table; with `arm`, check that it was trained for that chain."""
        return load_table(path, arm, cls)

    def check(self) -> None:
        """The chain is valid (`SpatialChain.create` validates every field) and the arrays fit
        it, one fit and one row of samples per training ray (the loader calls it; ValueError)."""
        chain = self.arm
        SpatialChain.create(**{f.name: getattr(chain, f.name)
                               for f in dataclasses.fields(SpatialChain)})
        n = chain.n
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {KINDS}, got {self.kind!r}")
        check_floor(self.floor)
        a = len(self.atlas_eta)
        if np.shape(self.atlas_eta) != (a,) or np.shape(self.atlas_targets) != (a, 3) or \
                np.shape(self.atlas_q) != (a, n) or np.shape(self.atlas_lam) != (a, 3):
            raise ValueError(f"atlas: expected targets ({a}, 3), q ({a}, {n}), lam ({a}, 3), "
                             f"got {np.shape(self.atlas_targets)}, {np.shape(self.atlas_q)}, "
                             f"{np.shape(self.atlas_lam)}")
        if (self.kind == "atlas") != (a > 0) or (self.kind == "rays") != (len(self.directions) > 0):
            raise ValueError(f"a {self.kind} table needs its own samples ({a} atlas samples, "
                             f"{len(self.directions)} rays)")
        top = self.top_cells
        if top is not None and (np.ndim(top) != 2 or np.asarray(top).dtype != bool
                                or 0 in np.shape(top)):
            raise ValueError(f"top_cells: expected a 2-D bool array or None, got "
                             f"{np.asarray(top).dtype} of shape {np.shape(top)}")
        if np.shape(self.centre) != (3,):
            raise ValueError(f"centre: expected shape (3,), got {np.shape(self.centre)}")
        if np.shape(self.q)[-1:] != (n,) or np.shape(self.lam)[-1:] != (3,):
            raise ValueError(f"q, lam: expected trailing axes {n} and 3, got {np.shape(self.q)} "
                             f"and {np.shape(self.lam)}")
        k = np.shape(self.fits.center)[-1]
        if np.shape(self.fits.breaks)[-1] != k + 1 or \
                np.shape(self.fits.coeffs)[-3:-1] != (k, n + 3):
            raise ValueError(f"fits: inconsistent shapes for a {n}-joint chain")
        if not all(np.all(np.isfinite(np.asarray(a))) for a in self.fits):
            raise ValueError("fits: non-finite values")
        # a mismatch would gather another ray's posture (jnp indexing clamps) instead of failing
        rays, samples = len(self.directions), len(self.radii)
        if np.shape(self.directions) != (rays, 3) or np.shape(self.fits.center)[0] != rays \
                or np.shape(self.eta) != (rays, samples) or np.shape(self.q)[:2] != (rays, samples):
            raise ValueError(f"directions, fits, eta, q: expected {rays} rays x {samples} radii, "
                             f"got {np.shape(self.directions)}, {np.shape(self.fits.center)}, "
                             f"{np.shape(self.eta)}, {np.shape(self.q)}")


def default_radii(chain: SpatialChain, n_samples: int) -> np.ndarray:
    """30 %..95 % of the reach bound from the pitch joint (the fully stretched and folded
    arms are singular)."""
    reach = pitch_reach(chain)
    return np.linspace(0.3 * reach, 0.95 * reach, n_samples)


@jax.jit(static_argnames="options")
def _newton_rays(chain, targets, q0, lam0, options, floor):
    return jax.vmap(newton_solve, (None, 0, 0, 0, None, None, None))(
        chain, targets, q0, lam0, options, None, floor)


def _continue_rays(chain, targets, found, q, lam, eta, floor=None):
    """Continuation along every ray at once (each sample warm-started from the ray's previous
    found one): it keeps the branch wherever it reaches the multistart optimum (docs/design.md
    fact 1); angles are unwrapped along each ray. Arrays (K, S, ...), updated copies."""
    floor = floor_array(floor)
    q, lam, eta = q.copy(), lam.copy(), eta.copy()
    free = ~np.any(np.isfinite(np.asarray(chain.joint_limits)), axis=1)  # (n,) unbounded joints
    k_rays = np.arange(len(targets))
    prev = np.where(found[:, 0], 0, -1)
    for s in range(1, targets.shape[1]):
        go = found[:, s] & (prev >= 0)
        p = np.maximum(prev, 0)
        cont = _newton_rays(chain, jnp.asarray(targets[:, s]), jnp.asarray(q[k_rays, p]),
                            jnp.asarray(lam[k_rays, p]), MULTISTART_OPTIONS, floor)
        take = go & (np.asarray(cont.status) == Status.CONVERGED) & \
            (np.asarray(cont.eta) <= eta[:, s] + SAME_ETA_TOL)
        q[take, s], lam[take, s], eta[take, s] = (np.asarray(x)[take] for x in
                                                  (cont.q, cont.lam, cont.eta))
        # unwrap the unbounded joints only: limited ones are returned within their limits
        step = np.asarray(wrap_angle(q[go, s] - q[go, p[go]]))
        q[go, s] = np.where(free, q[go, p[go]] + step, q[go, s])
        prev = np.where(found[:, s], s, prev)
    return q, lam, eta


def default_kind(chain: SpatialChain, floor: float | None = None) -> str:
    """rays for a chain with a COIN centre, no finite joint limit and no floor (the paper's
    setting), else atlas (module doc). A floor breaks the symmetry the rays rely on: a
    posture turned about the centre can put a joint through it. On turntable4 above a floor
    0.25 m below its base (300 random targets above it, against a 32-seed multistart with the
    floor), a 24-radius x 64-seed ray table reached the optimum on 98.3 %, missing 5 of the 11
    targets where the floor is active; a 1,024-sample atlas on all of them."""
    limited = bool(np.isfinite(np.asarray(chain.joint_limits)).any())
    return "rays" if has_coin_centre(chain) and not limited and floor is None else "atlas"


def training_defaults(chain: SpatialChain, kind: str | None = None,
                      floor: float | None = None) -> tuple[int, int]:
    """(n_samples, n_seeds) that `train` uses for this chain (and kind, and floor)."""
    return DEFAULTS[kind or default_kind(chain, floor)]


def train(chain: SpatialChain, *, kind: str | None = None, n_samples: int | None = None,
          n_seeds: int | None = None, degree: int = 10, seed: int = 0, progress: bool = False,
          radii=None, directions=None, floor: float | None = None,
          map_targets: int | None = None) -> SpatialTable:
    """Train a table of `kind` (default `default_kind`): "rays" (`train_rays`: n_samples
    radii per ray, `radii`, `directions` and `map_targets` as there, map_targets None:
    `top_map.MAP_TARGETS`) or "atlas" (`train_atlas`: n_samples targets). Defaults of
    n_samples and n_seeds per kind: `DEFAULTS`. With `floor` (a height y in the base frame)
    every sample keeps its joint origins above that plane, and the table remembers it:
    `coin.coin_solve` solves above it too. `progress` reports on stderr."""
    floor = check_floor(floor)
    kind = kind or default_kind(chain, floor)
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {KINDS}, got {kind!r}")
    samples, seeds = DEFAULTS[kind]
    samples, seeds = n_samples or samples, n_seeds or seeds
    if kind == "atlas":
        if radii is not None or directions is not None or map_targets is not None:
            raise ValueError("radii, directions, map_targets: only for a table of kind 'rays'")
        return train_atlas(chain, n_samples=samples, n_seeds=seeds, seed=seed,
                           progress=progress, floor=floor)
    return train_rays(chain, n_samples=samples, n_seeds=seeds, degree=degree, seed=seed,
                      progress=progress, radii=radii, directions=directions, floor=floor,
                      map_targets=MAP_TARGETS if map_targets is None else map_targets)


def check_floor(floor) -> float | None:
    """None, or the floor's height as a finite float (ValueError naming `floor`)."""
    if floor is None:
        return None
    try:
        value = float(floor)
    except (TypeError, ValueError):
        raise ValueError(f"floor: expected a height in m, got {floor!r}") from None
    if not np.isfinite(value):
        raise ValueError(f"floor: expected a finite height in m, got {floor!r}")
    return value


def train_atlas(chain: SpatialChain, *, n_samples: int, n_seeds: int, seed: int = 0,
                n_neighbours: int = ATLAS_NEIGHBOURS, progress: bool = False,
                floor: float | None = None) -> SpatialTable:
    """An atlas (`atlas` module doc): n_samples targets, the tips of random postures within
    the limits (and above `floor`); a multistart of n_seeds at each, then neighbour rounds
    (`atlas.refine`) until no sample improves. Samples where nothing converged are dropped."""
    if n_samples < 2:
        raise ValueError(f"n_samples: an atlas needs at least 2 samples, got {n_samples}")
    floor = check_floor(floor)
    targets = sample_targets(chain, n_samples, seed, floor)
    sol = multistart_solve(chain, targets, n_seeds=n_seeds, seed=seed, progress=progress,
                           floor=floor)
    sol = refine(chain, targets, sol, n_neighbours, MULTISTART_OPTIONS, lateral_axis(),
                 progress, floor)
    ok = sol.status == Status.CONVERGED
    if not ok.any():
        raise ValueError(f"training: the multistart found no minimum at any of {n_samples} "
                         "atlas targets; raise n_seeds")
    n = chain.n
    return SpatialTable(chain, np.asarray(chain.origin_xyz[0]), np.zeros(0), np.zeros((0, 0, n)),
                        np.zeros((0, 0, 3)), np.zeros((0, 0)), np.zeros((0, 0), bool),
                        _no_fits(n, 0), n_seeds, np.zeros((0, 3)), kind="atlas",
                        atlas_targets=targets[ok], atlas_q=sol.q[ok], atlas_lam=sol.lam[ok],
                        atlas_eta=sol.eta[ok], floor=floor)


def _no_fits(n: int, degree: int) -> PolyFit:
    """The fits of zero rays (one empty segment each)."""
    return PolyFit(np.zeros((0, 2)), np.zeros((0, 1)), np.ones((0, 1)),
                   np.zeros((0, 1, n + 3, degree + 1)), np.zeros((0, 1, n + 3)))


def train_rays(chain: SpatialChain, *, n_samples: int = DEFAULTS["rays"][0],
               n_seeds: int = DEFAULTS["rays"][1],
               degree: int = 10, seed: int = 0, progress: bool = False, radii=None,
               directions=None, floor: float | None = None,
               map_targets: int = MAP_TARGETS) -> SpatialTable:
    """Train along rays from the COIN centre (eq 19): multistart at every radius of every ray
    (one batched call), then continuation along each ray keeps the branch wherever it reaches
    the multistart optimum; jumps split each ray's piecewise fit (`core.fits`). Then COIN
    itself learns where the over-the-top turn is needed from map_targets random targets
    (`top_map`; 0: no map, the turn is tried everywhere).

    directions: (K, 3), ray 0 the x-axis; default `sphere_directions()` (22 rays);
    `X_AXIS` is the paper's single ray. Outermost radii where no ray has a strict minimum
    (beyond the true reach) are dropped, as are rays other than ray 0 with fewer than two
    minima; ValueError if the x-axis has fewer than two. Above `floor` where given (rays
    into the floor end where their samples do). `progress` shows a bar on stderr."""
    floor = check_floor(floor)
    if map_targets < 0:
        raise ValueError(f"map_targets: expected >= 0, got {map_targets}")
    centre = coin_centre(chain)
    directions = sphere_directions() if directions is None else check_directions(directions)
    radii = default_radii(chain, n_samples) if radii is None else np.asarray(radii, dtype=float)
    if radii.ndim != 1 or len(radii) < 2 or not np.all(np.isfinite(radii)) or radii[0] <= 0 \
            or np.any(np.diff(radii) <= 0):
        raise ValueError(f"radii: expected at least 2 increasing positive radii, got {radii}")
    targets = centre + radii[None, :, None] * directions[:, None, :]
    ref = multistart_solve(chain, targets.reshape(-1, 3), n_seeds=n_seeds, seed=seed,
                           progress=progress, floor=floor)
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
    q, lam, eta = _continue_rays(chain, targets, found, q, lam, eta[..., 0], floor)
    q[~found], lam[~found], eta[~found] = np.nan, np.nan, np.nan
    radii = radii[:keep]
    fits, jumps = [], np.zeros(found.shape, bool)
    for k in range(len(rays)):
        ok = np.flatnonzero(found[k])
        fit, starts = fit_piecewise(radii[ok], np.concatenate([q[k, ok], lam[k, ok]], 1), degree)
        fits.append(fit)
        jumps[k, ok[starts]] = True
    table = SpatialTable(chain, centre, radii, q, lam, eta, jumps, stack_fits(fits), n_seeds,
                         directions[rays], floor=floor)
    if not map_targets:
        return table
    return dataclasses.replace(table, top_cells=learn_top_cells(table, map_targets, seed,
                                                                progress))
