"""One vocabulary for both kinds of arm: each function here takes a planar or a spatial arm
(or its table) and calls `coin_jax.planar`'s or `coin_jax.spatial`'s function of the same
name, with the same arguments. Options are keyword-only; see each kind's function for the
defaults (they differ where the kinds' costs differ, e.g. the multistart's seed count).
"""

from __future__ import annotations

from pathlib import Path

from . import planar, spatial
from .core.table_file import load_table as _load_table


def _kind(obj):
    if isinstance(obj, (planar.PlanarArm, planar.TrainingTable)):
        return planar
    if isinstance(obj, (spatial.SpatialChain, spatial.SpatialTable)):
        return spatial
    raise TypeError(f"expected a PlanarArm, a SpatialChain or a table of one, got "
                    f"{type(obj).__name__}")


def train(arm, **options):
    """Train a table for `arm` (`planar.train` or `spatial.train`)."""
    return _kind(arm).train(arm, **options)


def coin_solve(table, targets, **options):
    """COIN for targets (T, 2) planar or (T, 3) spatial, one jitted call."""
    return _kind(table).coin_solve(table, targets, **options)


def solve_with_fallback(table, targets, **options):
    """COIN, then a multistart on the targets it failed: (Solution, SolvePath per task)."""
    return _kind(table).solve_with_fallback(table, targets, **options)


def multistart_solve(arm, targets, **options):
    """The global reference: a multistart per target, within the arm's joint limits."""
    return _kind(arm).multistart_solve(arm, targets, **options)


def active_limits(arm, q):
    """(..., n, 2) bool: the joint limits [lower, upper] that solutions q meet."""
    return _kind(arm).active_limits(arm, q)


def without_limits(arm):
    """The same arm with every joint unbounded."""
    return _kind(arm).without_limits(arm)


def load_table(path: str | Path, arm=None):
    """A `TrainingTable` or `SpatialTable`, as the file says; with `arm`, checked against it.
    Every load error is a one-line ValueError naming the file."""
    return _load_table(path, arm)
