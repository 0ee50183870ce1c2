"""Batches of independent Newton solves: lane compaction and chunked drivers.

Under vmap a `lax.while_loop` steps every lane until the slowest one stops, so a few tasks
that end at `max_iter` would cost every task `max_iter` iterations (docs/design.md).
`solve_batch` therefore runs every lane at most `first_pass` iterations, then gathers the
lanes still running into compact chunks and finishes them; every pass runs in cache-sized
blocks, and all passes are sweeps of one `lax.while_loop`, so the solver's loop is compiled
once; the loop's start and its final checks are one vmap each over the batch. It serves every
solver that describes its per-task loop as a `Kernel`.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Kernel(NamedTuple):
    """One task's Newton loop as pure functions (the problem and options closed over).

    The loop state is a NamedTuple with a boolean field `active` (False: the task is not
    solved at all, e.g. a non-finite or unreachable target, or a padding lane) and an integer
    field `it` (iterations taken).
    """

    init: Callable      # (target, q0, lam0) -> state
    running: Callable   # (state, cap) -> bool: not converged, not failed, fewer than cap its
    iterate: Callable   # (target, state, cap) -> state: steps while running(state, cap)
    finish: Callable    # (target, q0, lam0, state) -> Solution
    max_iter: int

    def solve(self, target, q0, lam0):
        """The whole solve of one task."""
        state = self.iterate(target, self.init(target, q0, lam0), self.max_iter)
        return self.finish(target, q0, lam0, state)


def rarely(pred, fn: Callable, default, *operands):
    """fn(*operands) where pred, else default (a pytree like fn's result). A one-trip
    while_loop instead of lax.cond: under vmap it runs fn only when some lane needs it
    (lax.cond would become a select and always run fn), and for one task only when that task
    does. fn must read its inputs from `operands`, not from its closure: the loop's body
    reads them through a select on the loop's own flag, so that XLA cannot hoist fn out of
    the loop as loop-invariant code (a closure's fn was hoisted into the enclosing Newton
    loop and ran on every iteration). Under vmap the lanes that do not need fn see zeros
    (their results are discarded), so their share of the work is trivial (the inertia
    correction of a zero matrix ends at once); passing every lane's own inputs through
    `lax.optimization_barrier` instead was no faster (one spatial11 target 1.015x, 300
    pairs). fn must therefore accept zeros."""
    def body(c):
        live = c[0]
        args = jax.tree_util.tree_map(lambda x: jnp.where(live, x, jnp.zeros_like(x)), operands)
        return jnp.zeros_like(live), fn(*args)
    return jax.lax.while_loop(lambda c: c[0], body, (pred, default))[1]


def first_true(mask, size: int, fill: int):
    """The indices of the first `size` True entries of a 1-D mask, in order, padded with
    `fill`: `jnp.nonzero(mask, size=size, fill_value=fill)[0]`, with one cumulative sum and
    one scatter where nonzero's lowering has two cumulative sums and a scatter-add (each
    cumulative sum several kernels for XLA:CPU to compile)."""
    rank = jnp.cumsum(mask) - 1
    slot = jnp.where(mask & (rank < size), rank, size)
    return jnp.full(size, fill, rank.dtype).at[slot].set(
        jnp.arange(mask.shape[0], dtype=rank.dtype), mode="drop", unique_indices=True)


def map_blocks(fn: Callable, args, block: int):
    """vmap(fn)(*args) over the leading axis in blocks of at most `block` rows
    (`map_chunks`): a block's intermediates stay in cache, where one batch-wide vmap streams
    every intermediate through memory (spatial11's warm starts over 2,000 targets: 83 us per
    target at once, 54 us in blocks of 64 targets)."""
    return map_chunks(jax.vmap(fn), args, block)


def _iterate_blocks(kernel: Kernel, targets, state, cap, block: int):
    """`kernel.iterate` over blocks of `block` lanes (`map_blocks`): each block also stops at
    its own slowest lane, not the batch's. `cap`: one iteration cap for all lanes, or one per
    lane."""
    caps = jnp.broadcast_to(jnp.asarray(cap), targets.shape[:1])
    return map_blocks(kernel.iterate, (targets, state, caps), block)


def solve_batch(kernel: Kernel, targets, q0, lam0, first_pass: int = 8,
                tail_fraction: float = 0.25, block: int = 1024, tail_step: int | None = None):
    """`vmap(kernel.solve)` over tasks (B, d), starts (B, n) and (B, m), with the same per-task
    results, but without running every task to the slowest one (module doc). Jittable; a
    batch of at most one block is plain `vmap(kernel.solve)`.

    Sweeps of S = tail_fraction * B lanes (whole blocks of `block` lanes, each block stopping
    at its own slowest lane): first the active lanes in order, S at a time, each at most
    `first_pass` iterations; then the lanes left unfinished, compacted, S at a time, to
    `kernel.max_iter`, or at most `tail_step` more iterations per sweep (the still
    unfinished ones are then gathered again). One sweep is one loop body whatever its kind,
    so the Newton loop has one instantiation (compile time). `kernel.init` and
    `kernel.finish` run as one vmap over all B lanes: in blocks (a `lax.map` each) they took
    1.08x the time of planar4's 100,000-target `coin_solve` and 1.10x spatial11's at 300
    targets (docs/benchmarks.md), and their plumbing added 21 kernels to each program."""
    batch = targets.shape[0]
    if batch <= block:  # one block: the compaction machinery would cost more than it saves
        return jax.vmap(kernel.solve)(targets, q0, lam0)
    size = min(math.ceil(tail_fraction * batch / block), math.ceil(batch / block)) * block

    def unfinished(st):
        return jax.vmap(kernel.running, (0, None))(st, kernel.max_iter)

    def sweep(carry):
        state, r = carry
        in_order = r * size < active
        idx = jax.lax.cond(in_order, lambda: jax.lax.dynamic_slice(order, (r * size,), (size,)),
                           lambda: first_true(unfinished(state), size, batch))
        sub = jax.tree_util.tree_map(lambda x: x.at[idx].get(mode="clip"), state)
        sub = sub._replace(active=sub.active & (idx < batch))  # fill lanes stay idle
        tail = kernel.max_iter if tail_step is None else \
            jnp.minimum(sub.it + tail_step, kernel.max_iter)
        cap = jnp.where(in_order, min(first_pass, kernel.max_iter), tail)
        sub = _iterate_blocks(kernel, targets.at[idx].get(mode="clip"), sub, cap, block)
        state = jax.tree_util.tree_map(lambda x, y: x.at[idx].set(y, mode="drop"), state, sub)
        return state, r + 1

    state = jax.vmap(kernel.init)(targets, q0, lam0)
    # the first pass takes the active lanes only, in order, so that lanes idle from the start
    # (padding, unreachable or non-finite targets, starts below a floor) fill none of its
    # blocks; `order` (padded with fill lanes) lists them, `active` counts them
    order, active = first_true(state.active, batch + size, batch), jnp.sum(state.active)
    state, _ = jax.lax.while_loop(lambda c: (c[1] * size < active) | jnp.any(unfinished(c[0])),
                                  sweep, (state, jnp.asarray(0)))
    return jax.vmap(kernel.finish)(targets, q0, lam0, state)


def map_chunks(solve: Callable, args, chunk: int):
    """solve(*args) -> pytree of arrays with a leading row axis, over equal chunks of at most
    `chunk` rows of args (arrays with that leading axis) one after another (jittable:
    `lax.map`; the last chunk padded with copies of the first row, dropped from the result):
    a large batch's intermediates then stay in cache. At most `chunk` rows: solve(*args)."""
    batch = jax.tree_util.tree_leaves(args)[0].shape[0]
    if batch <= chunk:
        return solve(*args)
    count = math.ceil(batch / chunk)
    size = math.ceil(batch / count)

    def split(x):
        x = jnp.concatenate([x, jnp.broadcast_to(x[:1], (count * size - batch, *x.shape[1:]))])
        return x.reshape(count, size, *x.shape[1:])

    out = jax.lax.map(lambda a: solve(*a), jax.tree_util.tree_map(split, args))
    return jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:])[:batch], out)


def chunked(solve: Callable, targets, chunk: int, progress: bool = False,
            desc: str = "multistart", whole: bool = False, fill=None):
    """solve(targets (chunk, d)) -> pytree of arrays with a leading task axis, over every
    chunk of `targets` (the last one padded with copies of the first task, or with rows of
    `fill` where given, so one compiled shape serves every call); NumPy results for the T
    tasks. Fewer tasks than a chunk are padded to the next power of two instead (a single
    target is not solved 64 times), unless `whole` (a caller with many small calls of varying
    size: one compiled shape for all). A solver whose loop skips non-finite tasks pads with
    fill=nan, so that the padding costs no iterations. `progress` shows a bar on stderr that
    counts finished chunks."""
    targets = np.asarray(targets)
    n_tasks = len(targets)
    if n_tasks == 0:
        raise ValueError("targets: expected at least one task")
    if not whole:
        chunk = min(chunk, 1 << (n_tasks - 1).bit_length())
    pad = (-n_tasks) % chunk
    rows = np.repeat(targets[:1], pad, 0) if fill is None else np.full((pad, *targets.shape[1:]),
                                                                         fill, targets.dtype)
    padded = np.concatenate([targets, rows]) if pad else targets
    starts = range(0, len(padded), chunk)
    if progress:
        from tqdm import tqdm
        starts = tqdm(starts, desc=desc, unit="chunk", leave=False)
    # block per chunk so the progress bar counts finished work, not dispatched work
    parts = [jax.block_until_ready(solve(padded[i:i + chunk])) for i in starts]
    return jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs])[:n_tasks],
                                  *parts)
