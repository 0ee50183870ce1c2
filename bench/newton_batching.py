"""Newton alone, before/after the batching levers (docs/design.md), on COIN's own starts.

python bench/newton_batching.py [TASKS]: times, on the planar4 preset and TASKS random reachable
targets (default 100,000) x the candidates of `coin_solve`, the plain `vmap(newton_solve)` and
`newton_solve_batch` (capped first pass, compacted tail, cache-sized blocks); wall and process
CPU time (the CPU time is steadier on a shared machine), and checks both give the same statuses.
"""

import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from coin_jax.planar import (SolverOptions, candidate_starts, multiplier_estimate, newton_solve,
                             newton_solve_batch, preset, random_targets, train)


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
    targets = random_targets(arm, n_tasks, seed=2)
    q0 = candidate_starts(table, targets)[0]
    lanes = q0.shape[0] * q0.shape[1]
    args = (arm, jnp.repeat(jnp.asarray(targets), q0.shape[1], 0), q0.reshape(lanes, arm.n),
            multiplier_estimate(arm, q0).reshape(lanes, 2), SolverOptions())
    solvers = {"vmap(newton_solve)": jax.vmap(newton_solve, (None, 0, 0, 0, None)),
               "newton_solve_batch": newton_solve_batch}
    statuses = []
    for name, solver in solvers.items():
        fn = jax.jit(solver, static_argnums=4)
        start = time.perf_counter()
        fn.lower(*args).compile()
        compile_s = time.perf_counter() - start
        wall, cpu = timed(fn, *args)
        statuses.append(np.asarray(fn(*args).status))
        print(f"{name:<20} {wall / n_tasks * 1e6:7.3f} us/task wall, {cpu / n_tasks * 1e6:7.3f} "
              f"us/task CPU, compile {compile_s:.2f} s ({lanes} lanes)")
    print("same statuses:", bool(np.all(statuses[0] == statuses[1])))
