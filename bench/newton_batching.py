"""Newton alone, by batch driver (docs/design.md, fact 7), on the default method's own starts.

python bench/newton_batching.py [TASKS]: on the planar4 preset and TASKS random reachable
targets (default 100,000), from every target's first lookup start (`coin.lookup_starts`), times
the plain `vmap` of the Newton loop and `core.batching.solve_batch` (sweeps of a share of the
lanes capped at `first_pass` iterations, then the stragglers compacted) with the first pass
of `newton_solve_batch` (8) and of `coin_solve` (2), each with its compile time; wall and
process CPU time (the CPU time is steadier on a shared machine, but counts both cores),
medians of repeats, and checks that every driver gives the same statuses and iterations.
"""

import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from coin_jax.core.batching import solve_batch
from coin_jax.planar import SolverOptions, preset, random_targets, train
from coin_jax.planar.coin import lookup_starts, ray_arrays
from coin_jax.planar.newton import direction_kernel


def timed(fn, *args, repeats=5):
    jax.block_until_ready(fn(*args))
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn(*args))
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    n_tasks = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    arm = preset("planar4")
    table = train(arm)
    targets = jnp.asarray(random_targets(arm, n_tasks, seed=2))
    cs0, lam0, _ = jax.jit(lambda t: lookup_starts(arm, ray_arrays(table), t))(targets)
    args = (targets, cs0[:, 0], lam0[:, 0])
    kernel = direction_kernel(arm, SolverOptions())
    solvers = {"vmap (plain)": jax.vmap(kernel.solve),
               "solve_batch 8": lambda t, a, b: solve_batch(kernel, t, a, b, 8, 0.25, 1024),
               "solve_batch 2": lambda t, a, b: solve_batch(kernel, t, a, b, 2, 0.25, 1024)}
    print(f"load average {os.getloadavg()[0]:.2f}; {n_tasks} lanes")
    results = []
    for name, solver in solvers.items():
        fn = jax.jit(solver)
        start = time.process_time()
        fn.lower(*args).compile()
        compile_s = time.process_time() - start
        wall, cpu = timed(fn, *args)
        results.append(jax.tree_util.tree_map(np.asarray, fn(*args)))
        print(f"{name:<16} {wall / n_tasks * 1e6:7.3f} us/task wall, {cpu / n_tasks * 1e6:7.3f} "
              f"us/task CPU, compile {compile_s:.2f} s CPU")
    it = results[0].iterations
    print(f"iterations mean {it.mean():.3f}, max {it.max()}; same statuses and iterations:",
          all(np.array_equal(r.status, results[0].status) and
              np.array_equal(r.iterations, it) for r in results[1:]))
    print(f"load average {os.getloadavg()[0]:.2f}")
