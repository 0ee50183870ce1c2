"""The posture that maximises the smallest margin over every edge (`mobile.maxmin_solve`,
the epigraph by the interior point) against an independent reference: scipy's SLSQP on the
same epigraph problem from random starts drawn with another generator and seed."""

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from coin_jax import mobile
from coin_jax.core.solution import Status
from coin_jax.spatial.problem import forward_kinematics, joint_frames

DATA = Path(__file__).parent / "data"
EXAMPLES = Path(__file__).parents[2] / "examples" / "robots"
REFERENCE_TOL = 1e-6  # kg m: the two solvers' smallest margins agree to this
FEASIBLE_TOL = 1e-8   # m, kg m: SLSQP's answer counts where it meets the constraints to this


def loaded(robot, load):
    return dataclasses.replace(robot.arm, tip_force=jnp.array([0.0, -load, 0.0]))


def slsqp_reference(chain, support, target, n_starts, seed, clearance=None):
    """max t s.t. FK(q) = target, margins(q) >= t, limits (and the floor), by SLSQP from
    n_starts uniform postures within the limits (numpy's generator): the best feasible t."""
    fk = jax.jit(lambda q: forward_kinematics(chain, q))
    fk_jac = jax.jit(jax.jacfwd(lambda q: forward_kinematics(chain, q)))
    margins = jax.jit(lambda q: mobile.edge_margins(chain, support, q))
    m_jac = jax.jit(jax.jacfwd(lambda q: mobile.edge_margins(chain, support, q)))
    heights = jax.jit(lambda q: joint_frames(chain, q)[1][:, 1] - support.floor)
    h_jac = jax.jit(jax.jacfwd(lambda q: joint_frames(chain, q)[1][:, 1]))
    n = chain.n
    limits = np.asarray(chain.joint_limits)
    cons = [{"type": "eq", "fun": lambda x: np.asarray(fk(x[:n])) - target,
             "jac": lambda x: np.hstack([np.asarray(fk_jac(x[:n])), np.zeros((3, 1))])},
            {"type": "ineq", "fun": lambda x: np.asarray(margins(x[:n])) - x[n],
             "jac": lambda x: np.hstack([np.asarray(m_jac(x[:n])),
                                         -np.ones((support.vertices.shape[0], 1))])}]
    if clearance is not None:
        cons.append({"type": "ineq", "fun": lambda x: np.asarray(heights(x[:n])) - clearance,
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
            (clearance is None or np.min(np.asarray(heights(q))) >= clearance - FEASIBLE_TOL)
        if feasible:
            best = max(best, float(np.min(np.asarray(margins(q)))))
    return best


def check_against_reference(chain, support, targets, ours, n_starts, seed, clearance=None):
    for i, target in enumerate(np.asarray(targets)):
        assert int(ours.status[i]) == Status.CONVERGED
        np.testing.assert_allclose(forward_kinematics(chain, ours.q[i]), target, atol=1e-9)
        ref = slsqp_reference(chain, support, target, n_starts, seed, clearance)
        assert abs(float(ours.margin[i]) - ref) <= REFERENCE_TOL, (i, float(ours.margin[i]), ref)


CART_TARGETS = [[0.55, 0.45, 0.3], [0.45, 0.55, -0.35], [0.6, 0.6, 0.0]]


@pytest.mark.slow
def test_cart_maxmin_matches_slsqp_multistart():
    """The cart (4 joints) with 3 kg at the tip, targets beside a corner of its polygon, where
    two edges compete: our multistart (32 seeds, jax key 0) and SLSQP from 32 uniform starts
    (numpy seed 1) find the same smallest margin."""
    robot = mobile.load_robot(DATA / "cart.json")
    chain = loaded(robot, 3.0)
    ours = mobile.maxmin_multistart(chain, robot.support, CART_TARGETS, n_seeds=32, seed=0)
    check_against_reference(chain, robot.support, CART_TARGETS, ours, 32, seed=1)


@pytest.mark.robots
@pytest.mark.slow
def test_tiago_maxmin_matches_slsqp_multistart(example_robot):
    """TIAGo (7 joints, 6 edges) with 3 kg at the tip: the multistart (32 seeds) against SLSQP
    from 48 uniform starts; the third target sits where two edges (front-right, right) share
    the smallest margin."""
    example_robot("tiago")
    robot = mobile.load_robot(EXAMPLES / "tiago.json")
    chain = loaded(robot, 3.0)
    targets = [[0.6, 0.6, -0.3], [0.7, 0.8, 0.0], [0.55, 0.5, -0.45]]
    ours = mobile.maxmin_multistart(chain, robot.support, targets, n_seeds=32, seed=0)
    check_against_reference(chain, robot.support, targets, ours, 48, seed=1)
    two_smallest = np.sort(np.asarray(ours.margins[2]))[:2]
    assert two_smallest[1] - two_smallest[0] < REFERENCE_TOL
