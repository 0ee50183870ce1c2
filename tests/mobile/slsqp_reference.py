"""SLSQP multistart references for the mobile solvers: the same problems solved by scipy
from uniform random postures (numpy's generator, a seed of the caller's), independent of the
interior point and of its seeds."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from coin_jax import mobile
from coin_jax.core.solution import Status
from coin_jax.spatial.problem import forward_kinematics, joint_frames, tilting_moment

REFERENCE_TOL = 1e-6  # kg m: the two solvers' smallest margins agree to this
FEASIBLE_TOL = 1e-8   # m, kg m: SLSQP's answer counts where it meets the constraints to this


def loaded(robot, load):
    return dataclasses.replace(robot.arm, tip_force=jnp.array([0.0, -load, 0.0]))


def slsqp_reference(chain, support, target, n_starts, seed, floor=None):
    """max t s.t. FK(q) = target, margins(q) >= t, limits (and heights >= floor), by SLSQP from
    n_starts uniform postures within the limits (numpy's generator): the best feasible t."""
    fk = jax.jit(lambda q: forward_kinematics(chain, q))
    fk_jac = jax.jit(jax.jacfwd(lambda q: forward_kinematics(chain, q)))
    margins = jax.jit(lambda q: mobile.edge_margins(chain, support, q))
    m_jac = jax.jit(jax.jacfwd(lambda q: mobile.edge_margins(chain, support, q)))
    heights = jax.jit(lambda q: joint_frames(chain, q)[1][:, 1])
    h_jac = jax.jit(jax.jacfwd(lambda q: joint_frames(chain, q)[1][:, 1]))
    n = chain.n
    limits = np.asarray(chain.joint_limits)
    cons = [{"type": "eq", "fun": lambda x: np.asarray(fk(x[:n])) - target,
             "jac": lambda x: np.hstack([np.asarray(fk_jac(x[:n])), np.zeros((3, 1))])},
            {"type": "ineq", "fun": lambda x: np.asarray(margins(x[:n])) - x[n],
             "jac": lambda x: np.hstack([np.asarray(m_jac(x[:n])),
                                         -np.ones((support.vertices.shape[0], 1))])}]
    if floor is not None:
        cons.append({"type": "ineq", "fun": lambda x: np.asarray(heights(x[:n])) - floor,
                     "jac": lambda x: np.hstack([np.asarray(h_jac(x[:n])), np.zeros((n, 1))])})
    rng = np.random.default_rng(seed)
    best = -np.inf
    for _ in range(n_starts):
        q0 = rng.uniform(limits[:, 0], limits[:, 1])
        x0 = np.append(q0, float(np.min(margins(q0))))
        res = minimize(lambda x: -x[n], x0, jac=lambda x: np.append(np.zeros(n), -1.0),
                       bounds=[tuple(b) for b in limits] + [(None, None)], constraints=cons,
                       method="SLSQP", options={"maxiter": 300, "ftol": 1e-12})
        q, t = res.x[:n], res.x[n]
        feasible = np.max(np.abs(np.asarray(fk(q)) - target)) < FEASIBLE_TOL and \
            np.min(np.asarray(margins(q))) >= t - FEASIBLE_TOL and \
            (floor is None or np.min(np.asarray(heights(q))) >= floor - FEASIBLE_TOL)
        if feasible:
            best = max(best, float(np.min(np.asarray(margins(q)))))
    return best


def check_against_reference(chain, support, targets, ours, n_starts, seed, floor=None):
    for i, target in enumerate(np.asarray(targets)):
        assert int(ours.status[i]) == Status.CONVERGED
        np.testing.assert_allclose(forward_kinematics(chain, ours.q[i]), target, atol=1e-9)
        ref = slsqp_reference(chain, support, target, n_starts, seed, floor)
        assert abs(float(ours.margin[i]) - ref) <= REFERENCE_TOL, (i, float(ours.margin[i]), ref)


def heights(chain, q):
    return joint_frames(chain, q)[1][..., 1]


def slsqp_single_axis(chain, target, floor, n_starts, seed):
    """min eta (lateral axis) s.t. FK(q) = target, limits, heights >= floor, by SLSQP from
    n_starts uniform postures: the best feasible eta."""
    fk = jax.jit(lambda q: forward_kinematics(chain, q))
    fk_jac = jax.jit(jax.jacfwd(lambda q: forward_kinematics(chain, q)))
    eta = jax.jit(lambda q: tilting_moment(chain, q))
    eta_grad = jax.jit(jax.grad(lambda q: tilting_moment(chain, q)))
    y = jax.jit(lambda q: heights(chain, q))
    y_jac = jax.jit(jax.jacfwd(lambda q: heights(chain, q)))
    limits = np.asarray(chain.joint_limits)
    cons = [{"type": "eq", "fun": lambda q: np.asarray(fk(q)) - target,
             "jac": lambda q: np.asarray(fk_jac(q))},
            {"type": "ineq", "fun": lambda q: np.asarray(y(q)) - floor,
             "jac": lambda q: np.asarray(y_jac(q))}]
    rng = np.random.default_rng(seed)
    best = np.inf
    for _ in range(n_starts):
        res = minimize(lambda q: float(eta(q)), rng.uniform(limits[:, 0], limits[:, 1]),
                       jac=lambda q: np.asarray(eta_grad(q)), method="SLSQP",
                       bounds=[tuple(b) for b in limits], constraints=cons,
                       options={"maxiter": 300, "ftol": 1e-12})
        if np.max(np.abs(np.asarray(fk(res.x)) - target)) < FEASIBLE_TOL and \
                np.min(np.asarray(y(res.x))) >= floor - FEASIBLE_TOL:
            best = min(best, float(eta(res.x)))
    return best
