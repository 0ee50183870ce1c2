"""Offline training along rays from the base (paper II.E, eq 19) and the `TrainingTable`.

The paper trains along the x-axis only. For targets R (cos a, sin a) on each training ray a
the global optimum is found by multistart. Three facts shape the fit (docs/design.md): on
the horizontal rays (a = 0, pi) the problem is mirror-symmetric (q -> -q, lam_2 -> -lam_2),
so one branch is kept by continuation; the global optimum changes family at isolated radii,
where sigma = [q, lam] jumps (`core.fits`); and one ray is not enough far from it, so by
default rays a = 0, 7.5, ..., 180 deg are trained (the mirror image of ray a serves -a).
The paper's fit is one degree-10 polynomial through the x-axis samples (eq 19); the default
fit has one polynomial per jump-free segment of every ray.

The multistart is followed by a neighbour exchange: every sample tries the optima of its
neighbours on the (ray, radius) grid as Newton starts and keeps a lower minimum, so a sample
whose seeds all missed the global family inherits it from a neighbour (few seeds suffice).
For an arm without limits the online solve reads the samples themselves, not the fits: the
`lookup` cells between two neighbouring rays and radii (their corners' postures as link
directions, multipliers and family labels), interpolated at query time (`coin`).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from ..core.angles import wrap_angle
from ..core.batching import chunked
from ..core.fits import PolyFit, fit_piecewise, fit_segments, stack_fits
from ..core.solution import MULTISTART_OPTIONS, SolverOptions, Status
from ..core.table_file import load_table, register, save_table
from .arm import Base, PlanarArm
from .multistart import multistart_solve, solve_candidates
from .problem import moment_scale

FIT_MODES = ("piecewise", "paper")
FAMILY_TOL = 0.3        # rad: two neighbouring samples (turned onto one ray) of one family
                        # differ by less in every link (measured: within a family <= 0.27 on
                        # 25 x 128 grids of planar4/7; a change of family moves links >= 0.8)
EXCHANGE_PASSES = 64    # most rounds of the neighbour exchange (each one re-solves only the
                        # samples next to a change)
EXCHANGE_CHUNK = 256    # samples per jitted call of the exchange (one compiled shape)


@register(PlanarArm, Base)
@dataclasses.dataclass(frozen=True)
class TrainingTable:
    """Global optima along the training rays and their fits; see `train`.

    Ray d points along directions[d]; directions[0] = 0 is the paper's x-axis.
    """

    KIND: ClassVar[str] = "planar"
    arm: PlanarArm
    directions: np.ndarray     # (D,) ray angles in [0, pi], rad
    radii: np.ndarray          # (S,) sample radii (the same on every ray), m
    q: np.ndarray              # (D, S, n) global-optimal absolute angles, continuous per ray
    lam: np.ndarray            # (D, S, 2) their multipliers
    eta: np.ndarray            # (D, S) their tilting moments, kg m (NaN: no minimum found)
    jumps: np.ndarray          # (D, S) bool: sample k starts a new family on ray d
    fits: PolyFit              # piecewise fit of every ray, leading ray axis D
    paper_fit: PolyFit         # the paper's: one polynomial through the x-axis samples (eq 19)
    degree: int
    n_seeds: int
    # answers the fallback found online: targets (E, 2), postures (E, n), multipliers (E, 2)
    extra_targets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    extra_q: np.ndarray | None = None
    extra_lam: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self):
        if self.extra_q is None:
            object.__setattr__(self, "extra_q", np.zeros((0, self.arm.n)))

    def with_extra_samples(self, targets, q, lam) -> "TrainingTable":
        """A table that also remembers these solved targets: the next query near one of
        them is warm-started from it (the paper's future work: update the training data
        online where the warm start failed)."""
        return dataclasses.replace(
            self, extra_targets=np.concatenate([self.extra_targets, np.asarray(targets)]),
            extra_q=np.concatenate([self.extra_q, np.asarray(q)]),
            extra_lam=np.concatenate([self.extra_lam, np.asarray(lam)]))

    @functools.cached_property
    def device(self) -> dict:
        """The arrays the online solve reads, converted once per table (not per call); built
        eagerly even when first asked for inside a traced function, so no tracer is cached."""
        lookup = lookup_arrays(self)
        with jax.ensure_compile_time_eval():
            return {"fits": PolyFit(*(jnp.asarray(a) for a in self.fits)),
                    "paper_fit": PolyFit(*(jnp.asarray(a) for a in self.paper_fit)),
                    "directions": jnp.asarray(self.directions),
                    "extra_targets": jnp.asarray(self.extra_targets),
                    "extra_q": jnp.asarray(self.extra_q),
                    "extra_lam": jnp.asarray(self.extra_lam),
                    "lookup": None if lookup is None else
                    {k: jnp.asarray(v) for k, v in lookup.items() if k != "family"},
                    "mixed_share": None if lookup is None else mixed_share(lookup, self.radii)}

    def axis_fit(self, mode: str = "piecewise") -> PolyFit:
        """The x-axis fit sigma(R) = [q*(R), lam*(R)] that the paper rotates: ray 0 of the
        piecewise fits, or ("paper") the paper's single degree-10 fit."""
        if mode not in FIT_MODES:
            raise ValueError(f"fit mode: expected one of {FIT_MODES}, got {mode!r}")
        if mode == "paper":
            return self.device["paper_fit"]
        return PolyFit(*(a[0] for a in self.device["fits"]))

    def jump_radii(self, ray: int = 0) -> list[float]:
        """Radii where the optimum changes family on a ray (half-way between samples)."""
        found = np.flatnonzero(np.isfinite(self.eta[ray]))
        return [float((self.radii[found[i - 1]] + self.radii[k]) / 2)
                for i, k in enumerate(found) if self.jumps[ray, k]]

    def fit_report(self) -> dict:
        """Jump radii on the x-axis and the largest fit residuals, q (rad) and lam."""
        n = self.arm.n
        return {"jump_radii": self.jump_radii(0),
                "rays_deg": np.rad2deg(self.directions).round(6).tolist(),
                **{mode: {"segments": int(np.asarray(f.center).shape[-1]),
                          "max_residual_q_rad": float(np.max(f.residual[..., :n])),
                          "max_residual_lambda": float(np.max(f.residual[..., n:]))}
                   for mode, f in (("piecewise", self.fits), ("paper", self.paper_fit))}}

    def save(self, path: str | Path) -> None:
        """Write a versioned .npz atomically (`core.table_file`)."""
        save_table(self, path)

    @classmethod
    def load(cls, path: str | Path, arm: PlanarArm | None = None) -> "TrainingTable":
        """Read a table; with `arm`, check that it was trained for that arm."""
        return load_table(path, arm, cls)

    def check(self) -> None:
        """Consistent shapes and a valid arm (the loader calls it; ValueError)."""
        a = self.arm
        PlanarArm.create(a.link_lengths, a.link_masses, a.com_offsets, a.joint_limits, a.name,
                         a.base)
        d, s, n = len(self.directions), len(self.radii), a.n
        if d < 1 or self.directions[0] != 0:
            raise ValueError("directions must start with the x-axis (0 rad)")
        if self.q.shape != (d, s, n) or self.lam.shape != (d, s, 2) or \
                self.eta.shape != (d, s) or self.jumps.shape != (d, s):
            raise ValueError("sample arrays have inconsistent shapes")
        e = len(self.extra_targets)
        if self.extra_targets.shape != (e, 2) or self.extra_q.shape != (e, n) or \
                self.extra_lam.shape != (e, 2):
            raise ValueError("extra samples have inconsistent shapes")
        for name, f, lead in (("paper_fit", self.paper_fit, ()), ("fits", self.fits, (d,))):
            k = np.shape(f.center)[-1]
            if k == 0 or np.shape(f.center) != lead + (k,) or np.shape(f.breaks) != lead + (k + 1,) \
                    or np.shape(f.coeffs)[:-1] != lead + (k, n + 2):
                raise ValueError(f"{name} has inconsistent shapes")
            if not all(np.all(np.isfinite(np.asarray(x))) for x in f):
                raise ValueError(f"{name} has non-finite values")


def _continue_branch(q, lam, mirror_symmetric: bool):
    """Unwrap the samples of one ray into a continuous history.

    On a mirror-symmetric ray, also pick, sample by sample, the mirror image closest to the
    previous sample; the first sample takes the branch with q_1 >= 0.
    """
    q, lam = q.copy(), lam.copy()
    if mirror_symmetric and q[0, 0] < 0:
        q[0], lam[0, 1] = -q[0], -lam[0, 1]
    for k in range(1, len(q)):
        direct = np.max(np.abs(wrap_angle(q[k] - q[k - 1])))
        mirrored = np.max(np.abs(wrap_angle(-q[k] - q[k - 1])))
        if mirror_symmetric and mirrored < direct:
            q[k], lam[k, 1] = -q[k], -lam[k, 1]
        q[k] = q[k - 1] + np.asarray(wrap_angle(q[k] - q[k - 1]))
    return q, lam


def training_radii(arm: PlanarArm, n_samples: int) -> np.ndarray:
    """Sample radii spanning the reachable annulus, kept just inside both boundaries
    (the stretched and folded arms are singular)."""
    lo, hi = arm.inner_reach, arm.reach
    span = hi - lo
    return np.linspace(lo + 0.01 * span, hi - 0.005 * span, n_samples)


def training_directions(n_rays: int) -> np.ndarray:
    """n_rays ray angles evenly over [0, pi]; with their mirror images they cover the circle."""
    return np.linspace(0.0, np.pi, n_rays) if n_rays > 1 else np.zeros(1)


def train(arm: PlanarArm, *, n_samples: int = 128, n_seeds: int = 128, degree: int = 10,
          seed: int = 0, progress: bool = False, n_rays: int = 25,
          global_search=multistart_solve) -> TrainingTable:
    """Globally solve targets along `n_rays` rays over [0, pi] and fit sigma(R) (eq 19).

    Every sample starts from n_seeds multistart seeds, then the neighbour exchange
    (`exchange_neighbours`) repairs the samples whose seeds all missed the global family.
    The defaults (25 rays 7.5 deg apart, 128 radii, 128 seeds) are the sweep's choice
    (docs/benchmarks.md): one start per target is then global outside the few mixed cells.
    n_rays = 1 is the paper's single x-axis. Within the arm's joint limits where it has
    them: the mirror branch is then used only where the limits are mirror-symmetric, and
    samples the limits forbid stay empty. `global_search` is the multistart (the signature of
    `multistart_solve`; e.g. `sharding.multistart_solve_sharded` with devices). `progress`
    shows a bar on stderr.
    """
    if n_samples < 2:
        raise ValueError(f"samples: need at least 2, got {n_samples}")
    if n_seeds < 1:
        raise ValueError(f"seeds: need at least 1, got {n_seeds}")
    if not 0 <= degree <= 30:
        raise ValueError(f"degree: expected 0..30, got {degree}")
    if n_rays < 1:
        raise ValueError(f"rays: need at least 1, got {n_rays}")
    radii = training_radii(arm, n_samples)
    directions = training_directions(n_rays)
    targets = (radii[None, :, None] * np.stack([np.cos(directions), np.sin(directions)], -1)
               [:, None, :])
    sol = global_search(arm, targets.reshape(-1, 2), n_seeds=n_seeds, seed=seed,
                        progress=progress)
    shape = (n_rays, n_samples)
    found = (np.asarray(sol.status) == Status.CONVERGED).reshape(shape)
    nan = lambda a: np.where(found[..., None], np.asarray(a).reshape(*shape, -1), np.nan)  # noqa: E731
    q, lam = nan(sol.q), nan(sol.lam)
    eta = np.where(found, np.asarray(sol.eta).reshape(shape), np.nan)
    q, lam, eta = exchange_neighbours(arm, targets, directions, q, lam, eta)
    found = np.isfinite(eta)
    jumps = np.zeros(shape, bool)
    rays = []
    for d, angle in enumerate(directions):
        # samples where multistart found no minimum (e.g. the singular, fully stretched arm,
        # or a target the limits forbid) stay NaN and out of the fit; without limits, too many
        # of them means too few seeds
        ok = np.flatnonzero(found[d])
        if len(ok) < (3 if arm.has_limits else max(3, n_samples // 2)):
            raise ValueError(f"training: multistart found a minimum for only {len(ok)} of "
                             f"{n_samples} samples on the {np.rad2deg(angle):.0f} deg ray; "
                             "raise --seeds" + (" or widen the limits" * arm.has_limits))
        symmetric = arm.mirror_symmetric and bool(np.isclose(np.sin(angle), 0.0, atol=1e-12))
        q[d, ok], lam[d, ok] = _continue_branch(q[d, ok], lam[d, ok], symmetric)
        sigma = np.concatenate([q[d, ok], lam[d, ok]], 1)
        fit, starts = fit_piecewise(radii[ok], sigma, degree)
        jumps[d, ok[starts]] = True
        rays.append(fit)
        if d == 0:
            paper = fit_segments(radii[ok], sigma, [np.arange(len(ok))], degree)
    return TrainingTable(arm, directions, radii, q, lam, eta, jumps, stack_fits(rays), paper,
                         degree, n_seeds)


def _turn(q, angle):
    """Postures (..., n) turned by `angle` (..., 1): every link rotated (eq 12-14)."""
    return q + angle


def neighbour_starts(q, directions):
    """Starts for every sample of q (D, S, n) from its four neighbours, (D, S, 4, n): the
    samples before and after it on its ray, and the same radius on the rays on either side,
    turned onto its ray. Beyond ray 0 and the last ray (0 and pi) lie the mirror images of
    their neighbours (ray a mirrored is ray -a with posture -q). NaN where there is none."""
    d = len(directions)
    a = np.asarray(directions)[:, None, None]
    pad = np.full_like(q[:, :1], np.nan)
    before = np.concatenate([pad, q[:, :-1]], 1)
    after = np.concatenate([q[:, 1:], pad], 1)
    lo, hi = (1, d - 2) if d > 1 else (0, 0)
    left = np.concatenate([_turn(-q[lo:lo + 1], a[:1] + a[lo:lo + 1]),
                           _turn(q[:-1], a[1:] - a[:-1])], 0)
    right = np.concatenate([_turn(q[1:], a[:-1] - a[1:]),
                            _turn(-q[hi:hi + 1], a[-1:] + a[hi:hi + 1])], 0)
    return np.stack([before, after, left, right], 2)


def exchange_neighbours(arm: PlanarArm, targets, directions, q, lam, eta,
                        options: SolverOptions = MULTISTART_OPTIONS):
    """Repair the samples whose multistart missed the global family: every sample tries its
    neighbours' optima (`neighbour_starts`) by Newton and keeps a lower converged minimum;
    the samples next to a change try again, until nothing changes. targets (D, S, 2), q
    (D, S, n), lam (D, S, 2), eta (D, S) with NaN where no minimum was found; returns the
    new (q, lam, eta)."""
    q, lam, eta = q.copy(), lam.copy(), eta.copy()
    shape = eta.shape
    flat_targets = np.asarray(targets, float).reshape(-1, 2)
    margin = 1e-9 * float(moment_scale(arm))
    todo = np.ones(shape, bool)
    for _ in range(EXCHANGE_PASSES):
        index = np.flatnonzero(todo)
        if not index.size:
            break
        starts = neighbour_starts(q, directions).reshape(-1, 4, arm.n)[index]
        sol = _solve_in_chunks(arm, flat_targets[index], starts, options)
        old = eta.reshape(-1)[index]
        better = (sol.status == Status.CONVERGED) & ~(sol.eta >= old - margin)
        changed = np.zeros(shape, bool)
        changed.reshape(-1)[index[better]] = True
        q.reshape(-1, arm.n)[index[better]] = sol.q[better]
        lam.reshape(-1, 2)[index[better]] = sol.lam[better]
        eta.reshape(-1)[index[better]] = sol.eta[better]
        todo = np.zeros(shape, bool)  # the neighbours of a changed sample (rays 0, pi: wrap)
        todo[:, 1:] |= changed[:, :-1]
        todo[:, :-1] |= changed[:, 1:]
        todo[1:] |= changed[:-1]
        todo[:-1] |= changed[1:]
        todo[0] |= changed[min(1, shape[0] - 1)]
        todo[-1] |= changed[max(shape[0] - 2, 0)]
    return q, lam, eta


@jax.jit(static_argnames=("options",))
def _polish(arm, targets, starts, options):
    return solve_candidates(arm, targets, starts, None, options)


def _solve_in_chunks(arm, targets, starts, options):
    """`solve_candidates` over (T, 2), (T, C, n) in chunks of EXCHANGE_CHUNK tasks (the last
    one padded), so that every call has one compiled shape; NumPy results."""
    targets, starts = np.asarray(targets), np.asarray(starts)
    return chunked(lambda i: _polish(arm, targets[i[:, 0]], starts[i[:, 0]], options),
                   np.arange(len(targets))[:, None], EXCHANGE_CHUNK, whole=True)


def _fill_along_rays(q, lam):
    """NaN samples (no minimum found) take the nearest found sample of their ray."""
    q, lam = q.copy(), lam.copy()
    for d in range(q.shape[0]):
        ok = np.flatnonzero(np.all(np.isfinite(q[d]), -1))
        if ok.size and ok.size < q.shape[1]:
            near = ok[np.argmin(np.abs(np.arange(q.shape[1])[:, None] - ok[None]), 1)]
            q[d], lam[d] = q[d, near], lam[d, near]
    return q, lam


def _mirror_towards(q, lam, reference):
    """Per sample, q or its mirror image (-q, lambda_2 -> -lambda_2), whichever is nearer the
    reference posture (on the horizontal rays both are global optima, docs/design.md fact 1)."""
    direct = np.max(np.abs(wrap_angle(q - reference)), -1)
    mirrored = np.max(np.abs(wrap_angle(-q - reference)), -1)
    flip = mirrored < direct
    q = np.where(flip[:, None], -q, q)
    lam = np.where(flip[:, None], lam * np.array([1.0, -1.0]), lam)
    return q, lam


def mixed_share(lookup: dict, radii) -> float:
    """The share of the workspace area (of targets uniform over it) in cells whose corners
    belong to more than one family: those targets get more than one start."""
    mixed = np.any(lookup["family"] != 0, -1)
    area = (radii[1:] ** 2 - radii[:-1] ** 2)[None, :] * np.ones(mixed.shape[0])[:, None]
    return float(np.sum(area * mixed) / np.sum(area))


def lookup_arrays(table: TrainingTable) -> dict | None:
    """The online warm start's cells for an arm without limits, or None (an arm with limits,
    fewer than two rays or rays not evenly spaced over [0, pi]: `coin` then rotates the ray
    fits).

    Cell (k, j) lies between rays k, k+1 and radii j, j+1; its corners are the samples
    (k, j), (k, j+1), (k+1, j), (k+1, j+1), turned onto ray k. Corners whose postures differ
    by less than FAMILY_TOL in every link share a family, labelled by its first corner (the
    family's representative): "family" (D-1, S-1, 4). "cells" (D-1, S-1, 4 (2n+2) + 4) holds
    per cell the corners' [cos q (n), sin q (n), lambda (2)], whether the cell has one family
    only, and the family labels of corners 1, 2, 3 (corner 0's is 0): which corners start a
    target depends on where in the cell it lies (`coin`). Also the grid: [first radius,
    radius step, ray step], and the rays' (cos a, sin a).
    """
    d, s, _ = table.q.shape
    if table.arm.has_limits or d < 2 or s < 2 or \
            not np.allclose(table.directions, training_directions(d), atol=1e-12) or \
            not np.allclose(np.diff(table.radii), table.radii[1] - table.radii[0], rtol=1e-9):
        return None
    step = np.pi / (d - 1)
    q, lam = _fill_along_rays(table.q, table.lam)
    if not np.all(np.isfinite(q)):
        return None
    # rays 0 and pi: the mirror branch continuous with the next ray
    q, lam = q.copy(), lam.copy()
    q[0], lam[0] = _mirror_towards(q[0], lam[0], q[1] - step)
    q[-1], lam[-1] = _mirror_towards(q[-1], lam[-1], q[-2] + step)
    corners_q = np.stack([q[:-1, :-1], q[:-1, 1:], q[1:, :-1] - step, q[1:, 1:] - step], 2)
    corners_lam = np.stack([lam[:-1, :-1], lam[:-1, 1:], lam[1:, :-1], lam[1:, 1:]], 2)
    family = np.zeros(corners_q.shape[:3], int)
    for c in range(1, 4):
        label = np.full(corners_q.shape[:2], c)
        for p in range(c - 1, -1, -1):  # the first representative within FAMILY_TOL
            near = (family[..., p] == p) & (np.max(np.abs(wrap_angle(
                corners_q[..., c, :] - corners_q[..., p, :])), -1) < FAMILY_TOL)
            label = np.where(near, p, label)
        family[..., c] = label
    one = np.all(family == 0, -1)
    values = np.concatenate([np.cos(corners_q), np.sin(corners_q), corners_lam], -1)
    cells = np.concatenate([values.reshape(*values.shape[:2], -1), one[..., None],
                            family[..., 1:]], -1)
    grid = np.array([table.radii[0], table.radii[1] - table.radii[0], step])
    return {"cells": cells.astype(values.dtype), "family": family, "grid": grid,
            "ray_cs": np.stack([np.cos(table.directions), np.sin(table.directions)], -1)}
