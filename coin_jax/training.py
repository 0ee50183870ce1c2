"""Offline training along rays from the base (paper II.E, eq 19) and the `TrainingTable` file.

The paper trains along the x-axis only. For targets R (cos a, sin a) on each training ray a
the global optimum is found by multistart. Three facts shape the fit (DESIGN.md facts 1-3):
on the horizontal rays (a = 0, pi) the problem is mirror-symmetric (q -> -q, lam_2 -> -lam_2),
so one branch is kept by continuation; the global optimum changes family at isolated radii,
where sigma = [q, lam] jumps; and one ray is not enough far from it, so by default rays
a = 0, 30, ..., 180 deg are trained (the mirror image of ray a serves -a).
`paper` mode fits one degree-10 polynomial through the x-axis samples (as eq 19); the
default `piecewise` mode fits one polynomial per jump-free segment of every ray.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .arm import PlanarArm, arm_from_dict
from .files import atomic_write
from .kinematics import wrap_angle
from .multistart import multistart_solve
from .newton import Status

TABLE_FORMAT_VERSION = 1
FIT_MODES = ("piecewise", "paper")
JUMP_RATIO = 8.0   # a move this many times the local median move between samples is a jump
JUMP_FLOOR = 1e-3  # ... and larger than this (rad, or multiplier units): ignores round-off


class PolyFit(NamedTuple):
    """Piecewise polynomial sigma(R) = [q(R), lam(R)]; K segments, coefficients highest first.

    Segment k covers [breaks[k], breaks[k+1]] and evaluates its polynomial in the scaled
    variable t = (R - center[k]) / halfwidth[k] (for conditioning).
    """

    breaks: jnp.ndarray      # (K + 1,)
    center: jnp.ndarray      # (K,)
    halfwidth: jnp.ndarray   # (K,)
    coeffs: jnp.ndarray      # (K, n + 2, degree + 1)
    residual: jnp.ndarray    # (K, n + 2) max |fit - sample| over the segment's samples


def evaluate_fit(fit: PolyFit, radius, ray=None):
    """sigma at one radius (clamped to the trained range): (n + 2,). Pure JAX, vmappable.

    For a fit with a leading ray axis (the piecewise fit of all rays) pass `ray`: only that
    ray's segment is gathered, not the whole table.
    """
    at = (lambda x: x) if ray is None else (lambda x: x[ray])  # noqa: E731
    breaks = at(fit.breaks)
    r = jnp.clip(radius, breaks[0], breaks[-1])
    k = jnp.clip(jnp.searchsorted(breaks, r, side="right") - 1, 0, breaks.shape[0] - 2)
    seg = (k,) if ray is None else (ray, k)
    t = (r - fit.center[seg]) / fit.halfwidth[seg]
    coeffs = fit.coeffs[seg]
    value = jnp.zeros(coeffs.shape[0], coeffs.dtype)
    for i in range(coeffs.shape[1]):  # Horner; the degree is static
        value = value * t + coeffs[:, i]
    return value


def _fit_segments(radii, sigma, segments, degree) -> PolyFit:
    """Least-squares polynomial per segment (a list of index arrays)."""
    n_sigma = sigma.shape[1]
    coeffs = np.zeros((len(segments), n_sigma, degree + 1))
    center, halfwidth = np.zeros(len(segments)), np.ones(len(segments))
    residual = np.zeros((len(segments), n_sigma))
    breaks = [radii[0]]
    for k, idx in enumerate(segments):
        r, y = radii[idx], sigma[idx]
        center[k] = (r[0] + r[-1]) / 2
        halfwidth[k] = max((r[-1] - r[0]) / 2, 1e-9)
        t = (r - center[k]) / halfwidth[k]
        deg = min(degree, len(idx) - 1)
        c = np.polynomial.polynomial.polyfit(t, y, deg)  # (deg + 1, n_sigma), lowest first
        coeffs[k, :, degree - deg:] = c[::-1].T
        residual[k] = np.max(np.abs(np.polynomial.polynomial.polyval(t, c).T - y), 0)
        # a break sits half-way between the last sample of one family and the first of the next
        breaks.append(radii[idx[-1]] if k == len(segments) - 1
                      else (radii[idx[-1]] + radii[segments[k + 1][0]]) / 2)
    return PolyFit(*(np.asarray(a) for a in (breaks, center, halfwidth, coeffs, residual)))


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


def _find_jumps(sigma, window: int = 6):
    """Samples k where sigma jumps between k-1 and k: some component moves JUMP_RATIO times
    more than its median move over the neighbouring samples (the optimum changed family;
    DESIGN.md fact 2: lam_1 jumps from -3.5 to -11.4 on the 4-link preset)."""
    diffs = np.abs(np.diff(sigma, axis=0))
    jumps = []
    for k in range(len(diffs)):
        near = np.concatenate([diffs[max(0, k - window):k], diffs[k + 1:k + 1 + window]])
        local = np.median(near, axis=0) if len(near) else np.zeros(sigma.shape[1])
        if np.any(diffs[k] > JUMP_RATIO * local + JUMP_FLOOR):
            jumps.append(k + 1)
    return jumps


@dataclasses.dataclass(frozen=True)
class TrainingTable:
    """Global optima along the training rays and their fits; see `train`.

    Ray d points along directions[d]; directions[0] = 0 is the paper's x-axis.
    """

    arm: PlanarArm
    directions: np.ndarray     # (D,) ray angles in [0, pi], rad
    radii: np.ndarray          # (S,) sample radii (the same on every ray), m
    q: np.ndarray              # (D, S, n) global-optimal absolute angles, continuous per ray
    lam: np.ndarray            # (D, S, 2) their multipliers
    eta: np.ndarray            # (D, S) their tilting moments, kg m (NaN: no minimum found)
    jumps: np.ndarray          # (D, S) bool: sample k starts a new family on ray d
    fits: dict                 # "piecewise": PolyFit with a leading ray axis D; "paper": x-axis
    degree: int
    n_seeds: int
    # answers found online by the fallback (issue 5): targets (E, 2), postures (E, n), (E, 2)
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

    def fit(self, mode: str = "piecewise") -> PolyFit:
        if mode not in self.fits:
            raise ValueError(f"fit mode: expected one of {FIT_MODES}, got {mode!r}")
        return PolyFit(*(jnp.asarray(a) for a in self.fits[mode]))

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
                   for mode, f in self.fits.items()}}

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> None:
        """Write a versioned .npz atomically (an interrupted save keeps the old file)."""
        arrays = {"format_version": np.asarray(TABLE_FORMAT_VERSION),
                  "arm_json": np.asarray(json.dumps(self.arm.to_dict())),
                  "directions": self.directions, "radii": self.radii, "q": self.q,
                  "lam": self.lam, "eta": self.eta, "jumps": self.jumps,
                  "degree": np.asarray(self.degree), "n_seeds": np.asarray(self.n_seeds),
                  "extra_targets": self.extra_targets, "extra_q": self.extra_q,
                  "extra_lam": self.extra_lam}
        for mode, f in self.fits.items():
            for field, value in f._asdict().items():
                arrays[f"{mode}.{field}"] = np.asarray(value)
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        atomic_write(path, buffer.getvalue())

    @classmethod
    def load(cls, path: str | Path, arm: PlanarArm | None = None) -> "TrainingTable":
        """Read a table; with `arm`, check that it was trained for that arm."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except FileNotFoundError:
            raise ValueError(f"{path}: no such file") from None
        except Exception as exc:  # zip, pickle and format errors of a corrupt/truncated file
            raise ValueError(f"{path}: not a readable training table ({type(exc).__name__}: "
                             f"{exc})") from None
        try:
            version = int(arrays["format_version"])
            if version != TABLE_FORMAT_VERSION:
                raise ValueError(f"format_version {version}, this coin_jax reads "
                                 f"{TABLE_FORMAT_VERSION}")
            table_arm = arm_from_dict(json.loads(str(arrays["arm_json"])), "arm_json")
            fits = {mode: PolyFit(*(arrays[f"{mode}.{f}"] for f in PolyFit._fields))
                    for mode in FIT_MODES}
            table = cls(table_arm, arrays["directions"], arrays["radii"], arrays["q"],
                        arrays["lam"], arrays["eta"], arrays["jumps"], fits,
                        int(arrays["degree"]), int(arrays["n_seeds"]), arrays["extra_targets"],
                        arrays["extra_q"], arrays["extra_lam"])
            table._check_shapes()
        except KeyError as exc:
            raise ValueError(f"{path}: not a coin_jax training table (missing {exc})") from None
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path}: invalid training table: {exc}") from None
        if arm is not None and not same_arm(arm, table_arm):
            raise ValueError(f"{path}: trained for arm {table_arm.name!r} "
                             f"{_arm_summary(table_arm)}, not for {arm.name!r} {_arm_summary(arm)}")
        return table

    def _check_shapes(self) -> None:
        d, s, n = len(self.directions), len(self.radii), self.arm.n
        if d < 1 or self.directions[0] != 0:
            raise ValueError("directions must start with the x-axis (0 rad)")
        if self.q.shape != (d, s, n) or self.lam.shape != (d, s, 2) or \
                self.eta.shape != (d, s) or self.jumps.shape != (d, s):
            raise ValueError("sample arrays have inconsistent shapes")
        e = len(self.extra_targets)
        if self.extra_targets.shape != (e, 2) or self.extra_q.shape != (e, n) or \
                self.extra_lam.shape != (e, 2):
            raise ValueError("extra samples have inconsistent shapes")
        for mode, lead in (("paper", ()), ("piecewise", (d,))):
            f = self.fits[mode]
            k = f.center.shape[-1]
            if k == 0 or f.center.shape != lead + (k,) or f.breaks.shape != lead + (k + 1,) \
                    or f.coeffs.shape[:-1] != lead + (k, n + 2):
                raise ValueError(f"{mode} fit has inconsistent shapes")
            if not all(np.all(np.isfinite(a)) for a in f):
                raise ValueError(f"{mode} fit has non-finite values")


def same_arm(a: PlanarArm, b: PlanarArm) -> bool:
    """Same parameters, joint limits included (a table trained without limits is not one
    trained with them)."""
    return a.n == b.n and all(
        np.allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=0)
        for x, y in ((a.link_lengths, b.link_lengths), (a.link_masses, b.link_masses),
                     (a.com_offsets, b.com_offsets))) \
        and np.array_equal(np.asarray(a.joint_limits), np.asarray(b.joint_limits))


def _arm_summary(arm: PlanarArm) -> str:
    return (f"(l={np.asarray(arm.link_lengths).tolist()}, "
            f"M={np.asarray(arm.link_masses).tolist()}, "
            f"lG={np.asarray(arm.com_offsets).tolist()})")


def training_radii(arm: PlanarArm, n_samples: int) -> np.ndarray:
    """Sample radii spanning the reachable annulus, kept just inside both boundaries
    (the stretched and folded arms are singular)."""
    lo, hi = arm.inner_reach, arm.reach
    span = hi - lo
    return np.linspace(lo + 0.01 * span, hi - 0.005 * span, n_samples)


def training_directions(n_rays: int) -> np.ndarray:
    """n_rays ray angles evenly over [0, pi]; with their mirror images they cover the circle."""
    return np.linspace(0.0, np.pi, n_rays) if n_rays > 1 else np.zeros(1)


def _pad_segments(fit: PolyFit, k_max: int) -> PolyFit:
    """Repeat the last segment (and break) so rays with fewer families stack; the duplicates
    are never selected before the real last segment by `evaluate_fit`."""
    pad = k_max - len(fit.center)
    rep = lambda a: np.concatenate([a, np.repeat(a[-1:], pad, 0)])  # noqa: E731
    return PolyFit(rep(fit.breaks), rep(fit.center), rep(fit.halfwidth), rep(fit.coeffs),
                   rep(fit.residual))


def train(arm: PlanarArm, n_samples: int = 200, n_seeds: int = 1024, degree: int = 10,
          seed: int = 0, progress: bool = False, n_rays: int = 7,
          global_search=multistart_solve) -> TrainingTable:
    """Globally solve targets along `n_rays` rays over [0, pi] and fit sigma(R) (eq 19).

    n_rays = 1 is the paper's single x-axis. `global_search` is the multistart used (same
    signature as `multistart_solve`; e.g. `sharding.multistart_solve_sharded` with devices,
    or the limited search of `limits.train_limited`). With joint limits the mirror branch is
    used only where the limits are mirror-symmetric, and samples the limits forbid may stay
    empty.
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
               [:, None, :]).reshape(-1, 2)
    sol = global_search(arm, targets, n_seeds=n_seeds, seed=seed, progress=progress)
    shape = (n_rays, n_samples)
    found = (np.asarray(sol.status) == Status.CONVERGED).reshape(shape)
    nan = lambda a: np.where(found[..., None], np.asarray(a).reshape(*shape, -1), np.nan)  # noqa: E731
    q, lam = nan(sol.q), nan(sol.lam)
    jumps = np.zeros(shape, bool)
    rays = []
    for d, angle in enumerate(directions):
        # samples where multistart found no minimum (e.g. the singular, fully stretched arm,
        # or a target the limits forbid) stay NaN and out of the fit; without limits, too many
        # of them means too few seeds
        ok = np.flatnonzero(found[d])
        if len(ok) < (3 if arm.has_limits else max(3, n_samples // 2)):
            raise RuntimeError(f"training: multistart found a minimum for only {len(ok)} of "
                               f"{n_samples} samples on the {np.rad2deg(angle):.0f} deg ray; "
                               "raise --seeds" + (" or widen the limits" * arm.has_limits))
        symmetric = arm.mirror_symmetric and bool(np.isclose(np.sin(angle), 0.0, atol=1e-12))
        q[d, ok], lam[d, ok] = _continue_branch(q[d, ok], lam[d, ok], symmetric)
        sigma = np.concatenate([q[d, ok], lam[d, ok]], 1)
        starts = _find_jumps(sigma)
        jumps[d, ok[starts]] = True
        bounds = [0, *starts, len(ok)]
        rays.append(_fit_segments(radii[ok], sigma,
                                  [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:])],
                                  degree))
        if d == 0:
            paper = _fit_segments(radii[ok], sigma, [np.arange(len(ok))], degree)
    k_max = max(len(f.center) for f in rays)
    piecewise = PolyFit(*(np.stack(a) for a in zip(*(_pad_segments(f, k_max) for f in rays))))
    eta = np.where(found, np.asarray(sol.eta).reshape(shape), np.nan)
    return TrainingTable(arm, directions, radii, q, lam, eta, jumps, {"piecewise": piecewise, "paper": paper}, degree, n_seeds)
