"""float32 COIN solves (x64 disabled in a context) against the float64 answer."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from coin_jax import Status, TrainingTable, coin_solve, constraint
from coin_jax.core.precision import (FLOAT32_MU0, FLOAT32_TOL, float32_options,
                                    options_for_dtype)
from coin_jax.core.solution import WARM_MU0, SolverOptions
from coin_jax.planar import moment_scale

# float32 accuracy bounds, relative to the moment scale (eta, kg m) and the reach (|h|, m)
ETA_RTOL = 10 * FLOAT32_TOL
H_RTOL = 10 * FLOAT32_TOL


def _targets(arm, count=256, seed=0):
    rng = np.random.default_rng(seed)
    radius = arm.reach * np.sqrt(rng.uniform(0.05, 0.95, count))
    beta = rng.uniform(-np.pi, np.pi, count)
    return np.stack([radius * np.cos(beta), radius * np.sin(beta)], 1)


def test_options_follow_the_dtype():
    assert options_for_dtype(jnp.float64).tol < FLOAT32_TOL
    assert options_for_dtype(jnp.float32) == float32_options()
    # float32 keeps the barrier above its resolution of the angles; a larger one is kept
    assert options_for_dtype(jnp.float64).mu0 == WARM_MU0 < FLOAT32_MU0
    assert float32_options().mu0 == FLOAT32_MU0
    assert float32_options(SolverOptions(mu0=0.1)).mu0 == 0.1


def test_float32_solve_matches_float64(planar4_table, tmp_path):
    targets = _targets(planar4_table.arm)
    reference = coin_solve(planar4_table, targets)
    assert np.all(reference.status == Status.CONVERGED)
    path = tmp_path / "table.npz"
    planar4_table.save(path)
    with jax.enable_x64(False), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # float64 NumPy inputs truncated to float32
        table = TrainingTable.load(path)  # arm and fits in float32, as without x64
        sol = coin_solve(table, targets, options=float32_options())
        sol = jax.tree_util.tree_map(np.asarray, sol)
    assert sol.q.dtype == np.float32 and sol.eta.dtype == np.float32
    assert np.all(sol.status == Status.CONVERGED)
    arm = planar4_table.arm
    eta_error = np.abs(sol.eta.astype(float) - np.asarray(reference.eta))
    h_error = np.max(np.abs(np.asarray(constraint(arm, sol.q.astype(float), targets))), 1)
    assert np.max(eta_error) <= ETA_RTOL * float(moment_scale(arm))
    assert np.max(h_error) <= H_RTOL * arm.reach
