"""Solver settings for float32 (accelerators); float64 stays the default.

The scaled KKT residual (`planar.problem.kkt_residual`) of a float32 Newton iterate stalls at a few
units of float32 round-off (eps = 1.2e-7): on the presets the median final residual is
3-7e-8, and tol = 3e-8 leaves about 1 % of tasks at max_iter. FLOAT32_TOL = 1e-6 (8 eps)
keeps a wide margin above that floor and costs the same 3-4 Newton iterations as float64's
1e-10 from COIN's warm starts. Train in float64 (multistart's tol 1e-10 is below float32's
reach) and solve online in float32: docs/precision.md gives the accuracy reached.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .solution import COLD_MU0, SolverOptions

FLOAT32_TOL = 1e-6
# the interior point's initial barrier in float32, at least: from the warm WARM_MU0 the
# fraction-to-boundary rule (tau = max(0.99, 1 - mu)) let slacks shrink below float32's
# resolution of the angles: 110 of the Franka Panda's 1,000 atlas targets ended singular
# (6 from 1e-2)
FLOAT32_MU0 = COLD_MU0


def float32_options(options: SolverOptions = SolverOptions()) -> SolverOptions:
    """`options` with a tolerance that float32 iterates reach, and an initial barrier of at
    least FLOAT32_MU0."""
    return dataclasses.replace(options, tol=FLOAT32_TOL, mu0=max(options.mu0, FLOAT32_MU0))


def options_for_dtype(dtype, options: SolverOptions = SolverOptions()) -> SolverOptions:
    """`options` as given for float64, `float32_options(options)` for narrower floats;
    e.g. `options_for_dtype(jnp.result_type(float))` follows the jax_enable_x64 setting."""
    return options if jnp.finfo(dtype).bits >= 64 else float32_options(options)
