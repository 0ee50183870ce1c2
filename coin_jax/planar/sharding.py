"""Batched solves sharded over JAX devices (one mesh axis over the tasks).

The tasks' leading axis is split over a 1-D `Mesh` with `NamedSharding(mesh, P("tasks"))`,
padded to a multiple of the device count with copies of the first task; every device runs
the single-device solver on its own shard under `jax.shard_map` (tasks are independent, so
there is no communication) and the answers equal the single-device ones task by task.

Multi-host (several processes, e.g. one per GPU host or a TPU pod slice): call
`jax.distributed.initialize()` (coordinator address, process count and id; automatic on
TPU pods and Slurm) in every process before any other JAX call, then call these functions in
every process with the same targets. `jax.devices()` then lists every process's devices, the
mesh spans them all, each process feeds only its own devices' shards
(`jax.make_array_from_callback`), and every process gets the whole result back as NumPy
arrays.

    import jax
    jax.distributed.initialize()  # multi-host only
    sol = coin_solve_sharded(table, targets, devices=resolve_devices("all"))
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from ..core.batching import chunked
from ..core.solution import MULTISTART_OPTIONS, Solution, SolverOptions
from .arm import PlanarArm
from .coin import (DEFAULT_CANDIDATES, METHODS, candidate_count, coin_batch, paper_batch,
                   ray_arrays)
from .multistart import multistart_chunk
from .training import TrainingTable

AXIS = "tasks"


def resolve_devices(spec: str | int | None = "all") -> list[jax.Device]:
    """Devices for a `--devices` option.

    "all" (or None): every device of every process (`jax.devices()`); "local": this
    process's devices; an integer N (or "N"): the first N of `jax.devices()`; "0,2,5":
    those device ids. Raises ValueError naming the option.
    """
    devices = jax.devices()
    if spec is None or spec == "all":
        return devices
    if spec == "local":
        return jax.local_devices()
    text = str(spec)
    try:
        if "," in text:
            by_id = {d.id: d for d in devices}
            return [by_id[int(i)] for i in text.split(",") if i.strip()]
        count = int(text)
    except (ValueError, KeyError):
        raise ValueError(f"--devices: expected 'all', 'local', a count or ids like '0,1', got "
                         f"{spec!r} (devices: {[d.id for d in devices]})") from None
    if not 1 <= count <= len(devices):
        raise ValueError(f"--devices: expected 1..{len(devices)} devices, got {count}")
    return devices[:count]


def task_mesh(devices=None) -> Mesh:
    """A 1-D mesh named "tasks" over `devices` (default: all)."""
    return Mesh(np.asarray(resolve_devices("all") if devices is None else list(devices)), (AXIS,))


def _shard_tasks(mesh: Mesh, x: np.ndarray, size: int):
    """x padded to `size` rows (copies of row 0), as a global array split over the mesh."""
    fill = x[:1] if len(x) else np.zeros((1, *x.shape[1:]), x.dtype)
    x = np.concatenate([x, np.repeat(fill, size - len(x), 0)])
    return jax.make_array_from_callback(x.shape, NamedSharding(mesh, P(AXIS)), lambda i: x[i])


def _to_host(solution: Solution, n: int) -> Solution:
    """The first n tasks of a sharded solution as NumPy arrays, in every process."""
    gather = (lambda x: np.asarray(x)) if jax.process_count() == 1 else \
        (lambda x: multihost_utils.process_allgather(x, tiled=True))
    return Solution(*(gather(x)[:n] for x in solution))


def _per_shard(local, mesh: Mesh):
    """local(tasks, *replicated) on every device's shard of the tasks. check_vma is off: the
    solver's loop carries start as unvarying constants (e.g. flags) and the shards never
    communicate, so the varying-axis typing has nothing to check."""
    return jax.shard_map(local, mesh=mesh, in_specs=(P(AXIS), P(), P()), out_specs=P(AXIS),
                         check_vma=False)


@functools.partial(jax.jit, static_argnames=("mesh", "method", "n_candidates", "options"))
def _coin_sharded(targets, arm, rays, mesh, method, n_candidates, options):
    def local(targets, arm, rays):
        if method == "paper":
            return paper_batch(arm, rays, targets, options)
        return coin_batch(arm, rays, targets, n_candidates, options)
    return _per_shard(local, mesh)(targets, arm, rays)


def coin_solve_sharded(table: TrainingTable, targets, *, method: str = "coin",
                       options: SolverOptions = SolverOptions(),
                       n_candidates: int = DEFAULT_CANDIDATES, devices=None) -> Solution:
    """`coin_solve` over the tasks (T, 2) split across `devices` (default: all); returns
    NumPy arrays, equal task by task to `coin_solve`'s."""
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    targets = np.asarray(targets, dtype=jnp.result_type(float))
    if targets.ndim != 2 or targets.shape[1] != 2:
        raise ValueError(f"targets: expected shape (T, 2), got {targets.shape}")
    mesh = task_mesh(devices)
    if method == "paper":  # as coin_solve: the paper's plain Newton from the x-axis fit
        rays = table.device["paper_fit"]
        options = dataclasses.replace(options, inertia_correction=False)
    else:
        n_candidates = candidate_count(table, n_candidates)
        rays = ray_arrays(table)
    size = -(-max(len(targets), 1) // mesh.size) * mesh.size
    sol = _coin_sharded(_shard_tasks(mesh, targets, size), table.arm, rays, mesh, method,
                        n_candidates, options)
    return _to_host(sol, len(targets))


@functools.partial(jax.jit, static_argnames=("mesh", "n_seeds", "options"))
def _multistart_sharded(targets, arm, key, mesh, n_seeds, options):
    local = functools.partial(multistart_chunk, n_seeds=n_seeds, options=options)
    return _per_shard(lambda t, a, k: local(a, t, k), mesh)(targets, arm, key)


def multistart_solve_sharded(arm: PlanarArm, targets, *, n_seeds: int = 1024, seed: int = 0,
                             options: SolverOptions = MULTISTART_OPTIONS, chunk: int = 64,
                             progress: bool = False, devices=None) -> Solution:
    """`multistart_solve` with every device solving `chunk` tasks per step (the same
    per-device work as one device's chunk); same arguments and results."""
    targets = np.asarray(targets, dtype=jnp.result_type(float))
    mesh = task_mesh(devices)
    key = jax.random.PRNGKey(seed)

    def solve(part):
        size = -(-len(part) // mesh.size) * mesh.size
        return _to_host(_multistart_sharded(_shard_tasks(mesh, part, size), arm, key, mesh,
                                            n_seeds, options), len(part))
    return Solution(*chunked(solve, targets, chunk * mesh.size, progress))
