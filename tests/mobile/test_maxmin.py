"""The posture that maximises the smallest margin over every edge (`mobile.maxmin_solve`,
the epigraph by the interior point) against an independent reference: scipy's SLSQP on the
same epigraph problem from random starts drawn with another generator and seed."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from slsqp_reference import REFERENCE_TOL, check_against_reference, loaded

from coin_jax import mobile
from coin_jax.core.solution import Status
from coin_jax.spatial.problem import forward_kinematics

DATA = Path(__file__).parent / "data"
EXAMPLES = Path(__file__).parents[2] / "examples" / "robots"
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


@pytest.mark.slow  # 9-15 s of its own compiling: the fast suite keeps about 4 min
def test_a_failing_task_is_a_status_and_leaves_the_others_alone():
    """vmapped over [a good target, a NaN target, one out of reach]: the first converges to a
    posture on the target whose smallest margin is the edge margins' minimum, the others end
    nonfinite and unreachable, without an exception."""
    robot = mobile.load_robot(DATA / "cart.json")
    chain = loaded(robot, 3.0)
    targets = jnp.array([[0.6, 0.6, 0.0], [np.nan, 0.6, 0.0], [5.0, 0.6, 0.0]])
    q0 = jnp.array([0.0, 0.2, 0.2, 0.2])
    sol = jax.jit(jax.vmap(lambda t: mobile.maxmin_solve(chain, robot.support, t, q0)))(targets)
    assert [Status(int(s)) for s in sol.status] == \
        [Status.CONVERGED, Status.NONFINITE, Status.UNREACHABLE]
    np.testing.assert_allclose(forward_kinematics(chain, sol.q[0]), targets[0], atol=1e-9)
    np.testing.assert_allclose(sol.margins[0], mobile.edge_margins(chain, robot.support,
                                                                   sol.q[0]), atol=1e-12)
    assert float(sol.margin[0]) == float(jnp.min(sol.margins[0]))
    with pytest.raises(ValueError, match="targets: expected shape"):
        mobile.maxmin_multistart(chain, robot.support, [0.6, 0.6, 0.0])


@pytest.mark.robots
@pytest.mark.slow
def test_tiago_pro_maxmin_matches_slsqp_multistart(example_robot):
    """TIAGo Pro's left arm with 6 kg beyond the left edge (notebooks/06's task): the left and
    the front edge share the smallest margin, as SLSQP from 48 uniform starts finds too. 128
    seeds: 32 (jax key 0) stopped at a local optimum 0.053 kg m short of SLSQP's, 32 with key
    1 at one 2.5e-4 short (its wrist has many nearly equal optima)."""
    example_robot("tiago_pro")
    robot = mobile.load_robot(EXAMPLES / "tiago_pro.json")
    chain = loaded(robot, 6.0)
    targets = [np.asarray(robot.arm.origin_xyz[0]) + np.array([0.3, -0.1, -0.65])]
    ours = mobile.maxmin_multistart(chain, robot.support, targets, n_seeds=128, seed=0)
    check_against_reference(chain, robot.support, targets, ours, 48, seed=1)
    two_smallest = np.sort(np.asarray(ours.margins[0]))[:2]
    assert two_smallest[1] - two_smallest[0] < REFERENCE_TOL
