"""Spatial COIN sharded over JAX devices (`core.sharding`: one mesh axis over the tasks,
multi-host included): every device runs `coin.coin_batch` on its own shard of each chunk of
CHUNK targets per device, so the answers equal `coin_solve`'s task by task.

On a CPU, JAX has one device unless `XLA_FLAGS=--xla_force_host_platform_device_count=N` is
set before JAX starts; N = the core count lets one call use every core (docs/devices.md).
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from ..core.batching import chunked
from ..core.sharding import per_shard, shard_tasks, task_mesh, to_host
from ..core.solution import Solution, SolverOptions
from .coin import CHUNK, DEFAULT_CANDIDATES, coin_arguments, coin_batch
from .newton import check_targets
from .problem import TippingAxis
from .training import SpatialTable


@functools.partial(jax.jit, static_argnames=("mesh", "options", "n_candidates", "over_the_top",
                                             "n_neighbours"))
def _coin_sharded(targets, chain, data, centre, axis, floor, mesh, options, n_candidates,
                  over_the_top, n_neighbours):
    def local(targets, chain, data, centre, axis, floor):
        return coin_batch(chain, data, centre, targets, options, axis, n_candidates,
                          over_the_top, n_neighbours, floor)
    return per_shard(local, mesh, 5)(targets, chain, data, centre, axis, floor)


def coin_solve_sharded(table: SpatialTable, targets, *, method: str = "coin",
                       options: SolverOptions = SolverOptions(),
                       n_candidates: int = DEFAULT_CANDIDATES, axis: TippingAxis | None = None,
                       over_the_top: bool | None = None, n_neighbours: int | None = None,
                       devices=None) -> Solution:
    """`spatial.coin_solve` over the tasks (T, 3) split across `devices` (default: all),
    CHUNK targets per device per call; NumPy arrays, equal task by task to `coin_solve`'s."""
    data, n_candidates, over_the_top, axis, floor = coin_arguments(
        table, method, n_candidates, axis, over_the_top, n_neighbours)
    mesh = task_mesh(devices)

    def solve(part):
        return to_host(_coin_sharded(shard_tasks(mesh, part), table.arm, data, table.centre,
                                     axis, floor, mesh, options, n_candidates, over_the_top,
                                     n_neighbours), len(part))
    return chunked(solve, check_targets(targets), CHUNK * mesh.size, fill=np.nan)
