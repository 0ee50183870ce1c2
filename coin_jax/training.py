"""Offline training along the x-axis (paper II.E, eq 19) and the `TrainingTable` file.

For targets (R, 0) the global optimum is found by multistart. Two facts shape the fit
(DESIGN.md facts 1-2): on the axis the problem is mirror-symmetric (q -> -q, lam_2 -> -lam_2),
so one branch is kept by continuation; and the global optimum changes family at isolated
radii, where sigma = [q, lam] jumps. `paper` mode fits one degree-10 polynomial through
everything (as eq 19); the default `piecewise` mode fits one polynomial per jump-free segment.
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


def evaluate_fit(fit: PolyFit, radius):
    """sigma at one radius (clamped to the trained range): (n + 2,). Pure JAX, vmappable."""
    r = jnp.clip(radius, fit.breaks[0], fit.breaks[-1])
    k = jnp.clip(jnp.searchsorted(fit.breaks, r, side="right") - 1, 0, fit.center.shape[0] - 1)
    t = (r - fit.center[k]) / fit.halfwidth[k]
    coeffs = fit.coeffs[k]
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


def _continue_branch(q, lam):
    """Pick, sample by sample, the mirror image closest to the previous sample, and unwrap.

    The first sample takes the branch with q_1 >= 0 (the shoulder above the axis).
    """
    q, lam = q.copy(), lam.copy()
    if q[0, 0] < 0:
        q[0], lam[0, 1] = -q[0], -lam[0, 1]
    for k in range(1, len(q)):
        direct = np.max(np.abs(wrap_angle(q[k] - q[k - 1])))
        mirrored = np.max(np.abs(wrap_angle(-q[k] - q[k - 1])))
        if mirrored < direct:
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
    """Global optima along the training axis and their fits; see `train`."""

    arm: PlanarArm
    radii: np.ndarray          # (S,) sample radii on the +x axis, m
    q: np.ndarray              # (S, n) global-optimal absolute angles, one branch, unwrapped
    lam: np.ndarray            # (S, 2) their multipliers
    eta: np.ndarray            # (S,) their tilting moments, kg m
    jumps: np.ndarray          # (J,) sample indices where the optimum changes family
    fits: dict                 # mode -> PolyFit
    degree: int
    n_seeds: int

    def fit(self, mode: str = "piecewise") -> PolyFit:
        if mode not in self.fits:
            raise ValueError(f"fit mode: expected one of {FIT_MODES}, got {mode!r}")
        return PolyFit(*(jnp.asarray(a) for a in self.fits[mode]))

    def fit_report(self) -> dict:
        """Largest fit residual per mode, for q (rad) and lam, and the jump radii."""
        return {"jump_radii": [float((self.radii[k - 1] + self.radii[k]) / 2) for k in self.jumps],
                **{mode: {"segments": int(len(f.center)),
                          "max_residual_q_rad": float(np.max(f.residual[:, :self.arm.n])),
                          "max_residual_lambda": float(np.max(f.residual[:, self.arm.n:]))}
                   for mode, f in self.fits.items()}}

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> None:
        """Write a versioned .npz atomically (an interrupted save keeps the old file)."""
        arrays = {"format_version": np.asarray(TABLE_FORMAT_VERSION),
                  "arm_json": np.asarray(json.dumps(self.arm.to_dict())),
                  "radii": self.radii, "q": self.q, "lam": self.lam, "eta": self.eta,
                  "jumps": np.asarray(self.jumps, dtype=np.int64),
                  "degree": np.asarray(self.degree), "n_seeds": np.asarray(self.n_seeds)}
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
            table = cls(table_arm, arrays["radii"], arrays["q"], arrays["lam"], arrays["eta"],
                        arrays["jumps"], fits, int(arrays["degree"]), int(arrays["n_seeds"]))
            table._check_shapes()
        except KeyError as exc:
            raise ValueError(f"{path}: not a coin_jax training table (missing {exc})") from None
        except ValueError as exc:
            raise ValueError(f"{path}: invalid training table: {exc}") from None
        if arm is not None and not same_arm(arm, table_arm):
            raise ValueError(f"{path}: trained for arm {table_arm.name!r} "
                             f"{_arm_summary(table_arm)}, not for {arm.name!r} {_arm_summary(arm)}")
        return table

    def _check_shapes(self) -> None:
        s, n = len(self.radii), self.arm.n
        if self.q.shape != (s, n) or self.lam.shape != (s, 2) or self.eta.shape != (s,):
            raise ValueError("sample arrays have inconsistent shapes")
        for mode, f in self.fits.items():
            k = len(f.center)
            if f.breaks.shape != (k + 1,) or f.coeffs.shape[:2] != (k, n + 2) or k == 0:
                raise ValueError(f"{mode} fit has inconsistent shapes")
            if not all(np.all(np.isfinite(a)) for a in f):
                raise ValueError(f"{mode} fit has non-finite values")


def same_arm(a: PlanarArm, b: PlanarArm) -> bool:
    return a.n == b.n and all(
        np.allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=0)
        for x, y in ((a.link_lengths, b.link_lengths), (a.link_masses, b.link_masses),
                     (a.com_offsets, b.com_offsets)))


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


def train(arm: PlanarArm, n_samples: int = 200, n_seeds: int = 1024, degree: int = 10,
          seed: int = 0, progress: bool = False) -> TrainingTable:
    """Globally solve targets (R, 0) along the x-axis and fit sigma(R) (eq 19)."""
    if n_samples < 2:
        raise ValueError(f"samples: need at least 2, got {n_samples}")
    if n_seeds < 1:
        raise ValueError(f"seeds: need at least 1, got {n_seeds}")
    if not 0 <= degree <= 30:
        raise ValueError(f"degree: expected 0..30, got {degree}")
    radii = training_radii(arm, n_samples)
    targets = np.stack([radii, np.zeros_like(radii)], -1)
    sol = multistart_solve(arm, targets, n_seeds=n_seeds, seed=seed, progress=progress)
    failed = np.flatnonzero(np.asarray(sol.status) != Status.CONVERGED)
    if failed.size:
        raise RuntimeError(f"training: multistart found no minimum for {failed.size} of "
                           f"{n_samples} samples (first at R={radii[failed[0]]:.4f} m); "
                           "raise --seeds")
    q, lam = _continue_branch(np.asarray(sol.q), np.asarray(sol.lam))
    sigma = np.concatenate([q, lam], 1)
    jumps = _find_jumps(sigma)
    bounds = [0, *jumps, n_samples]
    segments = [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
    fits = {"piecewise": _fit_segments(radii, sigma, segments, degree),
            "paper": _fit_segments(radii, sigma, [np.arange(n_samples)], degree)}
    return TrainingTable(arm, radii, q, lam, np.asarray(sol.eta), np.asarray(jumps, np.int64),
                         fits, degree, n_seeds)
