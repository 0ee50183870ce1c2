"""The floor as inequality constraints of the spatial interior point (`newton_solve(...,
floor=)`, the multistart, `mobile.maxmin_solve`, training and COIN): every joint origin stays
above the plane, against SLSQP on the same problem from random starts (another generator
and seed) and against the multistart with the floor."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from slsqp_reference import (REFERENCE_TOL, check_against_reference, heights, loaded,
                             slsqp_single_axis)

from coin_jax import mobile
from coin_jax.core.solution import Status
from coin_jax.spatial import coin_solve, newton_solve, spatial_presets, train
from coin_jax.spatial.atlas import sample_targets
from coin_jax.spatial.newton import multistart_solve
from coin_jax.spatial.training import SpatialTable, check_floor, default_kind

DATA = Path(__file__).parent / "data"
EXAMPLES = Path(__file__).parents[2] / "examples" / "robots"
HEIGHT_TOL = 1e-9  # m: the solvers' joint origins are at least this close to above the floor


def test_a_start_below_the_floor_does_not_enter_the_barrier():
    """Every posture of the cart's arm from a start above a floor at 0.5 m stays above it;
    a start with a joint below it ends at once as max_iter (no exception, the other task of
    the batch unaffected)."""
    chain = mobile.load_robot(DATA / "cart.json").arm
    target = jnp.array([0.7, 0.55, 0.0])
    q0 = jnp.array([[0.0, 0.2, 0.2, 0.2], [0.0, 1.8, 1.0, 0.3]])  # arm raised, arm lowered
    assert float(jnp.min(heights(chain, q0[0]))) > 0.5 > float(jnp.min(heights(chain, q0[1])))
    solve = jax.vmap(lambda q, floor: newton_solve(chain, target, q, jnp.zeros(3), floor=floor),
                     (0, None))
    sol = jax.jit(solve)(q0, jnp.asarray(0.5))
    assert int(sol.status[0]) == Status.CONVERGED
    assert float(jnp.min(heights(chain, sol.q[0]))) >= 0.5 - HEIGHT_TOL
    assert int(sol.status[1]) == Status.MAX_ITER and int(sol.iterations[1]) == 0
    # the tip is the chain's last point: a target below the plane is unreachable
    below = jax.jit(solve)(q0, jnp.asarray(0.6))  # the same program: the floor is traced
    assert np.all(np.asarray(below.status) == Status.UNREACHABLE)
    assert np.all(np.asarray(below.iterations) == 0)


def test_a_floor_makes_the_table_an_atlas_and_is_checked():
    """Turning a posture about the COIN centre can put a joint through the floor, so a
    floor makes the default table an atlas; the floor is a finite height."""
    chain = spatial_presets()["turntable4"]
    assert default_kind(chain) == "rays" and default_kind(chain, -0.25) == "atlas"
    assert check_floor(None) is None and check_floor(np.float32(0.5)) == 0.5
    for bad in (np.nan, np.inf, "low", [0.1, 0.2]):
        with pytest.raises(ValueError, match="floor: expected a"):
            check_floor(bad)
    with pytest.raises(ValueError, match="floor 5.0: only 0 of 256 random postures"):
        sample_targets(chain, 4, 0, floor=5.0)  # above every point the arm reaches


@pytest.mark.slow
def test_cart_single_axis_with_a_floor_matches_slsqp():
    """The cart under a plane at 0.55 m (its arm's shoulder at 0.8 m): the multistart (32
    seeds) against SLSQP from 32 uniform starts (numpy seed 1); the plane is active on the
    last two targets (the unconstrained optimum's elbow is below it) and not on the first."""
    chain = mobile.load_robot(DATA / "cart.json").arm
    targets = np.array([[0.65, 0.6, -0.1], [0.55, 0.56, 0.25], [0.5, 0.56, 0.3]])
    free = multistart_solve(chain, targets, n_seeds=32)
    ours = multistart_solve(chain, targets, n_seeds=32, floor=0.55)
    for i, target in enumerate(targets):
        assert int(ours.status[i]) == Status.CONVERGED
        assert float(jnp.min(heights(chain, ours.q[i]))) >= 0.55 - HEIGHT_TOL
        ref = slsqp_single_axis(chain, target, 0.55, 32, seed=1)
        assert abs(float(ours.eta[i]) - ref) <= REFERENCE_TOL, (i, float(ours.eta[i]), ref)
    below = [float(jnp.min(heights(chain, q))) < 0.55 for q in free.q]
    assert below == [False, True, True] and np.all(np.asarray(ours.eta[1:] > free.eta[1:]))


@pytest.mark.robots
@pytest.mark.slow
def test_tiago_with_a_floor_matches_slsqp(example_robot):
    """TIAGo under a plane at 0.6 m (a table top beside it; its shoulder at 0.86 m): the
    single-axis multistart and the max-min multistart against SLSQP; the plane is active
    where the unconstrained optimum's elbow dips below it (targets 2 and 3)."""
    example_robot("tiago")
    robot = mobile.load_robot(EXAMPLES / "tiago.json")
    targets = np.array([[0.6, 0.65, -0.2], [0.7, 0.62, 0.0], [0.5, 0.7, -0.3]])
    free = multistart_solve(robot.arm, targets, n_seeds=32)
    ours = multistart_solve(robot.arm, targets, n_seeds=32, floor=0.6)
    for i, target in enumerate(targets):
        assert int(ours.status[i]) == Status.CONVERGED
        assert float(jnp.min(heights(robot.arm, ours.q[i]))) >= 0.6 - HEIGHT_TOL
        ref = slsqp_single_axis(robot.arm, target, 0.6, 48, seed=1)
        assert abs(float(ours.eta[i]) - ref) <= REFERENCE_TOL, (i, float(ours.eta[i]), ref)
    assert all(float(jnp.min(heights(robot.arm, q))) < 0.6 for q in free.q[1:])
    chain = loaded(robot, 3.0)
    best = mobile.maxmin_multistart(chain, robot.support, targets, n_seeds=32, floor=0.6)
    assert all(float(jnp.min(heights(chain, q))) >= 0.6 - HEIGHT_TOL for q in best.q)
    check_against_reference(chain, robot.support, targets, best, 48, seed=1, floor=0.6)


@pytest.mark.slow
def test_coin_above_the_floor_is_global(tmp_path):
    """turntable4 (no joint limits) above a floor 0.25 m below its base: an atlas trained
    with the floor (1,024 samples x 32 seeds) reaches the optimum of a 32-seed multistart
    with the floor (another seed) on every one of 300 random targets above it, the floor
    active on some; every answer keeps its joints above the floor; a saved table keeps its
    floor, and a target below it is unreachable."""
    chain, floor = spatial_presets()["turntable4"], -0.25
    table = train(chain, n_samples=1024, n_seeds=32, floor=floor)
    assert table.kind == "atlas" and table.floor == floor
    lowest = jax.vmap(lambda q: jnp.min(heights(chain, q)))
    assert float(jnp.min(lowest(table.atlas_q))) >= floor - HEIGHT_TOL
    table.save(tmp_path / "t.npz")
    assert SpatialTable.load(tmp_path / "t.npz").floor == floor
    targets = np.concatenate([sample_targets(chain, 300, 7, floor), [[0.5, floor - 0.1, 0.2]]])
    sol = coin_solve(table, targets)
    ref = multistart_solve(chain, targets, n_seeds=32, seed=3, floor=floor)
    free = multistart_solve(chain, targets[:-1], n_seeds=32, seed=3)
    status, eta = np.asarray(sol.status), np.asarray(sol.eta)
    assert np.all(status[:-1] == Status.CONVERGED) and status[-1] == Status.UNREACHABLE
    assert np.all(np.asarray(ref.status[:-1]) == Status.CONVERGED)
    assert float(jnp.min(lowest(sol.q[:-1]))) >= floor - HEIGHT_TOL
    missed = np.flatnonzero(eta[:-1] > np.asarray(ref.eta[:-1]) + REFERENCE_TOL)
    assert missed.size == 0, (missed, eta[missed], np.asarray(ref.eta)[missed])
    active = np.asarray(lowest(free.q)) < floor
    assert active.sum() >= 5  # the floor matters: the unconstrained optima go through it
