"""The posture that maximises the smallest margin over every edge (`mobile.maxmin_solve`,
the epigraph by the interior point) against an independent reference: scipy's SLSQP on the
same epigraph problem from random starts drawn with another generator and seed."""

from pathlib import Path

import numpy as np
import pytest
from slsqp_reference import REFERENCE_TOL, check_against_reference, loaded

from coin_jax import mobile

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
