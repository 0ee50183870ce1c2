"""The training history sigma(R) = [q(R), lam(R)] of a ray as a piecewise polynomial (eq 19).

The global optimum changes family at isolated radii, where sigma jumps (on the planar4
preset lam_1 jumps from -3.5 to -11.4 at R = 0.70 m and the distal links flip): one
degree-10 polynomial cannot fit a jump, so `find_jumps` splits each ray into jump-free
segments and `fit_piecewise` fits one polynomial per segment (docs/design.md).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

JUMP_RATIO = 8.0   # a move this many times the local median move between samples is a jump
JUMP_FLOOR = 1e-3  # ... and larger than this (rad, or multiplier units): ignores round-off


class PolyFit(NamedTuple):
    """Piecewise polynomial sigma(R); K segments, coefficients highest first.

    Segment k covers [breaks[k], breaks[k+1]] and evaluates its polynomial in the scaled
    variable t = (R - center[k]) / halfwidth[k] (for conditioning). A fit of several rays has
    a leading ray axis on every field.
    """

    breaks: jnp.ndarray      # (K + 1,)
    center: jnp.ndarray      # (K,)
    halfwidth: jnp.ndarray   # (K,)
    coeffs: jnp.ndarray      # (K, n + m, degree + 1)
    residual: jnp.ndarray    # (K, n + m) max |fit - sample| over the segment's samples


def evaluate_fit(fit: PolyFit, radius, ray=None):
    """sigma at one radius (clamped to the trained range): (n + m,). Pure JAX, vmappable.

    For a fit with a leading ray axis pass `ray`: only that ray's segment is gathered, not
    the whole table.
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


def fit_segments(radii, sigma, segments, degree) -> PolyFit:
    """Least-squares polynomial per segment (a list of index arrays into the samples)."""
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


def find_jumps(sigma, window: int = 6) -> list[int]:
    """Samples k where sigma jumps between k-1 and k: some component moves JUMP_RATIO times
    more than its median move over the neighbouring samples (the optimum changed family):
    the `window` moves before and after, fewer at the ends, a NaN among them no median."""
    diffs = np.abs(np.diff(sigma, axis=0))  # (K, d)
    k = np.arange(len(diffs))
    # the neighbours of move k, as rows of diffs padded with `window` rows of inf each side
    offsets = np.r_[0:window, window + 1:2 * window + 1]
    pad = np.full((window, diffs.shape[1]), np.inf)
    near = np.concatenate([pad, diffs, pad])[k[:, None] + offsets]  # (K, 2 window, d)
    count = np.minimum(k, window) + np.minimum(len(diffs) - 1 - k, window)
    ordered = np.sort(near, axis=1)  # the padding's inf last (a NaN after it)
    middle = lambda i: np.take_along_axis(ordered, i[:, None, None], 1)[:, 0]  # noqa: E731
    local = (middle((count - 1) // 2) + middle(count // 2)) / 2  # np.median's middle two
    local = np.where(count[:, None] > 0, local, 0.0)
    local = np.where(np.isnan(near).any(1), np.nan, local)
    return (k[np.any(diffs > JUMP_RATIO * local + JUMP_FLOOR, axis=1)] + 1).tolist()


def fit_piecewise(radii, sigma, degree) -> tuple[PolyFit, list[int]]:
    """One polynomial per jump-free segment of a ray's samples (radii (S,), sigma (S, n + m)).
    Returns the fit and the samples that start a new family (`find_jumps`)."""
    starts = find_jumps(sigma)
    bounds = [0, *starts, len(radii)]
    return fit_segments(radii, sigma, [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:])],
                        degree), starts


def stack_fits(fits) -> PolyFit:
    """Fits of several rays as one PolyFit with a leading ray axis. Rays with fewer families
    repeat their last segment (and break); `evaluate_fit` never selects a duplicate before the
    real last segment."""
    k_max = max(len(f.center) for f in fits)

    def pad(fit):
        rep = lambda a: np.concatenate([a, np.repeat(a[-1:], k_max - len(fit.center), 0)])  # noqa: E731
        return PolyFit(*(rep(np.asarray(a)) for a in fit))

    return PolyFit(*(np.stack(a) for a in zip(*(pad(f) for f in fits))))
