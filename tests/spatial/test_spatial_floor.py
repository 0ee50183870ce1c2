"""The floor's closed-form derivatives (`problem.height_derivatives`): against autodiff of the
kinematics on random chains, and the floor solves they give against those of the autodiff
formulation they replaced (jacfwd rows, hessian curvature), on spatial11 and turntable4."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax import spatial as sp
from coin_jax.core.solution import SolverOptions
from coin_jax.spatial import newton as snewton
from coin_jax.spatial.problem import height_derivatives

DERIV_TOL = 1e-12  # x the largest entry: closed form against autodiff
Q_TOL = 1e-8       # rad: the same iterates as the autodiff formulation, to round-off
ETA_TOL = 1e-11    # x moment_scale
TASKS = 200        # per chain
FLOOR = -0.05      # m: just below the first joint (the base origin): no reaching under it


def _autodiff_rows(chain, q, floor):
    return None if floor is None else jax.jacfwd(lambda x: sp.joint_heights(chain, x))(q)


def _autodiff_curvature(chain, q, z_f):
    return jax.hessian(lambda x: jnp.dot(z_f, sp.joint_heights(chain, x)))(q)


def random_chain(rng, n):
    """Random offsets, fixed rotations, axes, masses, limits and tip load."""
    rots = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)]
    rots = [r * np.sign(np.linalg.det(r)) for r in rots]  # proper rotations
    half = rng.uniform(1.0, 2.5, n)
    return sp.SpatialChain.create(rng.uniform(-0.3, 0.3, (n, 3)), rng.normal(size=(n, 3)),
                                  rng.uniform(0.3, 3.0, n), rng.uniform(-0.1, 0.1, (n, 3)),
                                  rng.uniform(-0.2, 0.2, 3), origin_rot=np.stack(rots),
                                  joint_limits=np.stack([-half, half], 1),
                                  tip_force=rng.normal(size=3))


@pytest.mark.parametrize("n", [pytest.param(4, marks=pytest.mark.slow),
                               pytest.param(7, marks=pytest.mark.slow), 11])
def test_height_derivatives_match_autodiff(n):
    rng = np.random.default_rng(n)
    closed = jax.jit(height_derivatives)
    autodiff = jax.jit(lambda c, q, z: (sp.joint_heights(c, q), _autodiff_rows(c, q, 0.0),
                                        _autodiff_curvature(c, q, z)))
    for _ in range(3):
        chain = random_chain(rng, n)
        q, z = rng.uniform(-np.pi, np.pi, n), rng.uniform(0.0, 2.0, n)
        for got, want in zip(closed(chain, q, z), autodiff(chain, q, z)):
            np.testing.assert_allclose(got, want, rtol=0, atol=DERIV_TOL * np.max(np.abs(want)))


def floor_tasks(chain, seed):
    """TASKS targets reached by postures with every joint origin above FLOOR, starts 0.3 rad
    from those postures (some of them on or below the floor) and their multiplier estimates."""
    rng = np.random.default_rng(seed)
    heights = jax.jit(jax.vmap(lambda x: sp.joint_heights(chain, x)))
    q = rng.uniform(-np.pi, np.pi, (20 * TASKS, chain.n))
    q = q[np.all(np.asarray(heights(q)) > FLOOR + 0.02, 1)][:TASKS]
    assert len(q) == TASKS
    targets = jax.vmap(lambda x: sp.forward_kinematics(chain, x))(q)
    q0 = jnp.asarray(q + rng.normal(0, 0.3, q.shape))
    return targets, q0, jax.vmap(lambda x: sp.multiplier_estimate(chain, x))(q0)


@pytest.mark.slow  # two floor solvers per chain: a minute of compiling
@pytest.mark.parametrize("name", ["spatial11", "turntable4"])
def test_floor_solves_match_the_autodiff_formulation(name, monkeypatch):
    chain = sp.spatial_presets()[name]
    targets, q0, lam0 = floor_tasks(chain, seed=len(name))
    options, floor = SolverOptions(), jnp.asarray(FLOOR)

    def solve():
        return jax.jit(jax.vmap(lambda t, q, l: snewton.newton_solve(
            chain, t, q, l, options, floor=floor)))(targets, q0, lam0)

    new = solve()
    monkeypatch.setattr(snewton, "_floor_rows", _autodiff_rows)
    monkeypatch.setattr(snewton, "_floor_curvature", _autodiff_curvature)
    ref = solve()
    status = np.asarray(new.status)
    np.testing.assert_array_equal(status, np.asarray(ref.status))
    np.testing.assert_array_equal(np.asarray(new.iterations), np.asarray(ref.iterations))
    ok = status == 0
    assert np.mean(ok) >= 0.5  # the comparison has substance
    np.testing.assert_allclose(np.asarray(new.q)[ok], np.asarray(ref.q)[ok], rtol=0, atol=Q_TOL)
    scale = float(sp.moment_scale(chain)[0])
    np.testing.assert_allclose(np.asarray(new.eta)[ok], np.asarray(ref.eta)[ok], rtol=0,
                               atol=ETA_TOL * scale)
