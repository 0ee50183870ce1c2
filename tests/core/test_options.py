"""Which initial barrier each solver starts from (docs/limits.md, "Where the barrier starts")."""

from coin_jax import COLD_MU0, WARM_MU0, SolverOptions
from coin_jax.adaptive.closed_loop import LOOP_OPTIONS as PLANAR_LOOP_OPTIONS
from coin_jax.core.solution import MULTISTART_OPTIONS
from coin_jax.mobile.closed_loop import LOOP_OPTIONS as MOBILE_LOOP_OPTIONS
from coin_jax.mobile.maxmin import MAXMIN_OPTIONS


def test_warm_starts_start_small_and_random_or_far_ones_at_the_cold_barrier():
    assert SolverOptions().mu0 == WARM_MU0 < COLD_MU0
    # random seeds, max-min's start below the margins, and the loops as they were measured
    for options in (MULTISTART_OPTIONS, MAXMIN_OPTIONS, PLANAR_LOOP_OPTIONS, MOBILE_LOOP_OPTIONS):
        assert options.mu0 == COLD_MU0
