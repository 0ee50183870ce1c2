"""TIAGo's posture updates in the closed loop (`coin-jax adapt --robot
examples/robots/tiago.json` with the defaults): warm starts recorded from that run where the
interior point used to fail."""

from pathlib import Path

import jax
import numpy as np
import pytest

from coin_jax import Status, mobile
from coin_jax.mobile.closed_loop import LOOP_OPTIONS
from coin_jax.spatial import newton_solve

pytestmark = pytest.mark.robots
TIAGO = Path(__file__).parents[2] / "examples/robots/tiago.json"


@pytest.fixture(scope="module")
def tiago(example_robot):
    example_robot("tiago")
    return mobile.load_robot(TIAGO)


def test_warm_start_near_two_active_limits_is_singular_not_nan(tiago):
    """Sample 100 of the default run: the previous posture has arm_2 and arm_3 at their lower
    limits; from its multipliers the iterate presses into both until a slack rounds to 0
    (NaN, status nonfinite, before the fix). Now singular with a finite posture, and the
    loop's second try (zero multipliers) converges."""
    q1 = np.array([1.8285055238085752, -1.5335759362624088, -3.534291728512847,
                   2.016941335507664, 1.5282869354725372, 0.17608710293693128,
                   -1.4001119077151294])
    lam = np.array([-5.4677667752816195, -1.601061547347754, -0.7278764379480644])
    target = np.array([0.5649122413366302, 0.6861679589098629, -0.014])
    axis = jax.tree_util.tree_map(lambda a: a[2], mobile.edge_axes(tiago.support))
    warm = newton_solve(tiago.arm, target, q1, lam, LOOP_OPTIONS, axis)
    assert int(warm.status) == Status.SINGULAR
    assert np.all(np.isfinite(np.asarray(warm.q))) and np.isfinite(float(warm.eta))
    cold = newton_solve(tiago.arm, target, q1, np.zeros(3), LOOP_OPTIONS, axis)
    assert int(cold.status) == Status.CONVERGED
