"""Wall-clock timing of jitted calls: compile apart, then the median of repeats."""

import statistics
import time

import jax


def time_call(fn, *args, repeats: int = 5):
    """Returns (first_call_s, median_s): the first call includes tracing and compilation."""
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return first, statistics.median(times)
