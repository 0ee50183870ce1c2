"""Joint limits on spatial chains: the interior point of spatial/newton.py
against scipy SLSQP, a limit that cuts off the unconstrained optimum, unbounded chains
unchanged, the Franka Panda within its limits.

Every chain but the Panda has 5 joints, and every 5-joint multistart has the same seeds, chunk
and chain name: one compilation serves them all (chain arrays, limits included, are traced)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from coin_jax import spatial as sp
from coin_jax import wrap_angle
from coin_jax import SolverOptions, Status
from coin_jax.cli.peers import SLSQP_FTOL

ETA_TOL = 1e-7          # kg m: our optimum vs SLSQP's best
Q_TOL = 1e-4            # rad: the optimal postures, wrapped
FEASIBILITY_TOL = 1e-9  # m for |h|, rad beyond a limit
N_SEEDS, CHUNK = 32, 4  # the one multistart shape of the 5-joint tests
NAME = "five"  # names are static (pytree metadata): one name, one compiled multistart


def turntable5(limits=None):
    chain = sp.turntable_chain([0.5, 0.4, 0.3, 0.2], [4.0, 3.0, 2.0, 1.0], name=NAME)
    return chain if limits is None else dataclasses.replace(chain, joint_limits=jnp.asarray(limits))


def random_chain(rng):
    """5 joints with random offsets, axes and masses; limits of half-width 1.2 ... 2.4 rad
    about random centres, one joint unbounded."""
    n = 5
    centre, half = rng.uniform(-0.5, 0.5, n), rng.uniform(1.2, 2.4, n)
    limits = np.stack([centre - half, centre + half], 1)
    limits[rng.integers(n)] = [-np.inf, np.inf]
    origins = np.concatenate([[[0.0, 0.0, 0.0]], rng.uniform(-0.1, 0.1, (n - 1, 3))
                              + [0.3, 0.0, 0.0]])
    tip = np.array([0.25, 0.0, 0.0])
    return sp.SpatialChain.create(origins, rng.normal(size=(n, 3)), rng.uniform(0.5, 3.0, n),
                                  np.concatenate([origins[1:], [tip]]) / 2, tip,
                                  joint_limits=limits, name=NAME)


def targets_within_limits(chain, rng, count):
    """Tips of random postures inside the limits: reachable within them."""
    lim = np.where(np.isfinite(chain.joint_limits), chain.joint_limits, [-np.pi, np.pi])
    q = rng.uniform(lim[:, 0], lim[:, 1], (count, chain.n))
    return np.asarray(jax.vmap(sp.forward_kinematics, (None, 0))(chain, jnp.asarray(q)))


def solve(chain, targets):
    """The multistart, its batch padded to whole chunks: one compiled shape for every test
    (a batch smaller than a chunk would compile its own)."""
    targets = np.asarray(targets)
    padded = np.concatenate([targets, np.repeat(targets[:1], -len(targets) % CHUNK, 0)])
    sol = sp.multistart_solve(chain, padded, n_seeds=N_SEEDS, chunk=CHUNK)
    return jax.tree_util.tree_map(lambda x: x[:len(targets)], sol)


# jitted with the chain as an argument: compiled once per joint count
eta, eta_grad = jax.jit(sp.tilting_moment), jax.jit(jax.grad(sp.tilting_moment, 1))
fk, fk_jac = jax.jit(sp.forward_kinematics), jax.jit(jax.jacfwd(sp.forward_kinematics, 1))
newton = jax.jit(sp.newton_solve)  # one task; every 5-joint test shares its compilation


def slsqp_best(chain, target, starts):
    """scipy SLSQP with the limits as bounds and h = 0 (3 equalities): the lowest-eta feasible
    successful run over the starts, (eta, q); (inf, None) if none."""
    bounds = [tuple(None if np.isinf(b) else float(b) for b in pair)
              for pair in np.asarray(chain.joint_limits)]
    cons = {"type": "eq", "fun": lambda q: np.asarray(fk(chain, q)) - target,
            "jac": lambda q: np.asarray(fk_jac(chain, q))}
    best = (np.inf, None)
    for q0 in starts:
        r = minimize(lambda q: float(eta(chain, q)), q0, jac=lambda q: np.asarray(eta_grad(chain, q)),
                     method="SLSQP", bounds=bounds, constraints=cons,
                     options={"maxiter": 300, "ftol": SLSQP_FTOL})
        if r.success and np.max(np.abs(np.asarray(fk(chain, r.x)) - target)) <= FEASIBILITY_TOL \
                and r.fun < best[0]:
            best = (float(r.fun), r.x)
    return best


def task(sol, t):
    return type(sol)(*(np.asarray(x[t]) for x in sol))


def assert_feasible(chain, target, sol):
    """Converged within the limits and on the target; returns the active limits."""
    lim = np.asarray(chain.joint_limits)
    assert sol.status == Status.CONVERGED
    assert np.all(sol.q >= lim[:, 0] - FEASIBILITY_TOL) and np.all(sol.q <= lim[:, 1] + FEASIBILITY_TOL)
    tip = np.asarray(sp.forward_kinematics(chain, sol.q))
    assert np.max(np.abs(tip - target)) <= FEASIBILITY_TOL
    return np.asarray(sp.active_limits(chain, sol.q))


# pinned from the solver before joint limits (commit ceab9e3) on the targets of
# test_unbounded_chains_unchanged: iteration counts and eta of the multistart winners
PINNED = [([12, 8, 14, 14],
           [-4.115696665519827, -2.3871960312580556, -1.9056785516017443, -4.403521456800585]),
          ([8, 17, 3, 6],
           [-0.015122509236746962, 5.327406828430837, 5.2436430801841185, -1.0811212009593012])]


@pytest.mark.slow
def test_unbounded_chains_unchanged():
    rng = np.random.default_rng(7)
    limited = random_chain(np.random.default_rng(3))
    for chain, (iterations, eta) in zip([turntable5(), sp.without_limits(limited)], PINNED):
        assert not np.any(np.isfinite(chain.joint_limits))
        sol = solve(chain, targets_within_limits(chain, rng, CHUNK))
        assert np.all(sol.status == Status.CONVERGED)
        np.testing.assert_array_equal(sol.iterations, iterations)
        np.testing.assert_allclose(sol.eta, eta, rtol=0, atol=1e-12)
        assert not np.any(sp.active_limits(chain, sol.q))
    np.testing.assert_array_equal(sp.without_limits(limited).joint_limits,
                                  np.tile([-np.inf, np.inf], (limited.n, 1)))


@pytest.mark.slow
@pytest.mark.parametrize("chain_seed", [0, 1])
def test_matches_slsqp_on_random_chains(chain_seed):
    rng = np.random.default_rng(chain_seed)
    chain = random_chain(rng)
    targets = targets_within_limits(chain, rng, CHUNK)
    sol = solve(chain, targets)
    lim = np.where(np.isfinite(chain.joint_limits), chain.joint_limits, [-np.pi, np.pi])
    for t, target in enumerate(targets):
        ours = task(sol, t)
        assert_feasible(chain, target, ours)
        starts = [ours.q + rng.normal(0, 0.02, chain.n) for _ in range(2)] + \
            [rng.uniform(lim[:, 0], lim[:, 1]) for _ in range(6)]
        eta, q = slsqp_best(chain, target, starts)
        assert abs(ours.eta - eta) <= ETA_TOL, (ours.eta, eta)
        np.testing.assert_allclose(wrap_angle(ours.q - q), 0.0, atol=Q_TOL)


def test_limit_that_excludes_the_unconstrained_optimum():
    target = np.array([[0.6, 0.5, 0.3]])
    base = np.tile([-3.0, 3.0], (5, 1))
    base[0] = [-1.5, 1.5]  # the turntable faces forward: no mirror optimum (yaw + pi)
    free = solve(turntable5(base), target)
    assert free.status[0] == Status.CONVERGED
    assert not np.any(sp.active_limits(turntable5(base), free.q))
    q_free = free.q[0]
    j = 1 + int(np.argmax(np.abs(q_free[1:])))
    limits = base.copy()
    side = int(q_free[j] > 0)  # cut the optimum's largest pitch angle 0.3 rad short of it
    limits[j, side] = q_free[j] - np.sign(q_free[j]) * 0.3
    chain = turntable5(limits)
    sol = solve(chain, target)
    active = assert_feasible(chain, target[0], task(sol, 0))
    assert active[j, side]
    assert sol.eta[0] > free.eta[0] + 1e-3  # the cut costs tilting moment
    eta, _ = slsqp_best(chain, target[0], [sol.q[0] + 0.02, q_free])
    assert abs(sol.eta[0] - eta) <= ETA_TOL
    # the local solve from the unconstrained optimum, outside the limits, moves inside first
    local = newton(chain, jnp.asarray(target[0]), jnp.asarray(q_free), jnp.asarray(free.lam[0]))
    assert abs(float(local.eta) - sol.eta[0]) <= ETA_TOL
    np.testing.assert_array_equal(sp.active_limits(chain, local.q), active)


def test_statuses_and_seeds_within_one_sided_limits():
    chain = turntable5([[-1.0, 1.0], [0.5, np.inf], [-np.inf, -0.2], [-2.0, 2.0],
                        [-np.inf, np.inf]])
    seeds = np.asarray(sp.random_postures(chain, jax.random.PRNGKey(0), 256))
    assert np.all((seeds >= [-1.0, 0.5, -0.2 - 2 * np.pi, -2.0, -np.pi])
                  & (seeds <= [1.0, 0.5 + 2 * np.pi, -0.2, 2.0, np.pi]))
    targets = np.array([[0.5, 0.6, 0.2], [np.nan, 0.0, 0.0], [10.0, 0.0, 0.0], [0.4, 0.2, -0.3]])
    sol = solve(chain, targets)
    np.testing.assert_array_equal(sol.status[1:3], [Status.NONFINITE, Status.UNREACHABLE])
    for t in (0, 3):
        assert_feasible(chain, targets[t], task(sol, t))
    assert sp.active_limits(chain, sol.q).shape == (4, 5, 2)


def test_limits_that_block_the_target_end_singular_never_nonfinite():
    """Targets within the reach bound that the limits put out of reach (two behind the
    turntable's yaw range, one too close for the curl the pitch limits allow): the iterate
    presses into two or three limits geometrically while lam and z grow, until a slack rounds
    to 0; that step used to return NaN (status nonfinite from finite inputs). Now it is
    refused: singular, the last iterate, finite and within the limits. The multistart's
    candidates end the same way."""
    lim = np.array([[-1.0, 1.0], [-0.3, 1.2], [-0.2, 1.5], [-0.2, 1.5], [-0.2, 1.5]])
    chain = turntable5(lim)
    targets = np.array([[-0.6, -0.4, -0.2], [-0.5, 0.0, 0.3], [0.6, 0.2, 0.1]])
    q0 = np.tile([0.3, 0.1, 0.3, 0.4, 0.2], (3, 1))
    sol = [newton(chain, jnp.asarray(t), jnp.asarray(q), jnp.zeros(3)) for t, q in zip(targets, q0)]
    sol = jax.tree_util.tree_map(lambda *x: np.stack(x), *sol)
    np.testing.assert_array_equal(sol.status, [Status.SINGULAR] * 3)
    assert np.all(np.asarray(sol.iterations) < 30)  # refused before the cap, not at it
    for s in (sol, solve(chain, targets)):
        q = np.asarray(s.q)
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(np.asarray(s.eta)))
        assert np.all((q >= lim[:, 0]) & (q <= lim[:, 1]))
        assert not np.any(np.asarray(s.status) == Status.NONFINITE)


def test_panda_reaches_targets_in_front_within_its_limits(panda):
    rng = np.random.default_rng(5)
    # 0.3 ... 0.6 m ahead, 0.1 ... 0.7 m up, +-0.3 m to the side (COIN frame: y up)
    targets = np.stack([rng.uniform(0.3, 0.6, 8), rng.uniform(0.1, 0.7, 8),
                        rng.uniform(-0.3, 0.3, 8)], 1)
    sol = sp.multistart_solve(panda, targets, n_seeds=N_SEEDS)
    for t, target in enumerate(targets):
        assert_feasible(panda, target, task(sol, t))


@pytest.mark.slow  # 9-15 s of its own compiling: the fast suite keeps about 4 min
def test_the_options_barrier_and_margin_reach_the_interior_point():
    """`SolverOptions.margin` and `mu0` are the spatial interior point's, as the planar
    one's: a start on a limit is moved `margin` inside before the first step (seen at
    max_iter 0), and another initial barrier takes another path to the same optimum."""
    chain = turntable5([[-1.0, 1.0]] + [[-2.0, 2.0]] * 4)
    solve = jax.jit(sp.newton_solve, static_argnames="options")
    target = jnp.asarray(targets_within_limits(chain, np.random.default_rng(3), 1)[0])
    q0 = jnp.array([-1.0, 0.3, 0.3, 0.3, 0.3])
    for margin in (0.01, 0.2):
        start = solve(chain, target, q0, jnp.zeros(3),
                      options=SolverOptions(max_iter=0, margin=margin))
        assert float(start.q[0]) == pytest.approx(-1.0 + margin, abs=1e-12)
    sols = [solve(chain, target, q0, jnp.zeros(3), options=SolverOptions(mu0=mu0))
            for mu0 in (1e-2, 1e-1)]
    assert all(int(s.status) == Status.CONVERGED for s in sols)
    assert abs(float(sols[0].eta) - float(sols[1].eta)) <= ETA_TOL
    assert int(sols[0].iterations) != int(sols[1].iterations)
