"""The small shared kernels of core/: block-wise vmap, compaction indices and angle gaps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax.core.angles import angle_gap, wrap_angle
from coin_jax.core.batching import chunked, first_true, map_blocks, rarely


def _rarely_cholesky(pred, a):
    return rarely(pred, lambda a: jnp.linalg.cholesky(a + 2.0 * jnp.eye(3)), jnp.eye(3), a)


@pytest.mark.parametrize("lanes", [None, 6])
def test_rarely_gives_fn_or_the_default_and_keeps_fn_inside_its_loop(lanes):
    """Its answers, and the point of it: fn stays inside the one-trip loop (XLA hoisted a fn
    that read its inputs from its closure out of the loop as loop-invariant code, so it ran
    whether needed or not), alone and under vmap."""
    rng = np.random.default_rng(0)
    m = rng.normal(size=(6, 3, 3))
    a = jnp.asarray(m @ np.swapaxes(m, 1, 2))
    pred = jnp.asarray([True, False, True, False, False, True])
    fn = jax.jit(_rarely_cholesky) if lanes is None else jax.jit(jax.vmap(_rarely_cholesky))
    args = (pred[0], a[0]) if lanes is None else (pred, a)
    got = np.asarray(fn(*args)).reshape(-1, 3, 3)
    for i, row in enumerate(got):
        want = np.linalg.cholesky(np.asarray(a[i]) + 2 * np.eye(3)) if pred[i] else np.eye(3)
        np.testing.assert_allclose(row, want, rtol=1e-12, atol=1e-12)
    hlo = fn.lower(*args).compile().as_text()
    entry = hlo[hlo.index("\nENTRY"):]
    entry = entry[:entry.index("\n}")]
    assert "while(" in entry and "potrf" not in entry, "fn was hoisted out of rarely's loop"


@pytest.mark.parametrize("rows, block", [(10, 4), (12, 4), (3, 8), (1, 1)])
def test_map_blocks_is_vmap_whatever_the_block(rows, block):
    rng = np.random.default_rng(rows)
    x, y = jnp.asarray(rng.normal(size=(rows, 3))), jnp.asarray(rng.normal(size=(rows,)))

    def fn(a, b):
        return {"sum": jnp.sum(a) * b, "outer": jnp.outer(a, a)}

    got, want = map_blocks(fn, (x, y), block), jax.vmap(fn)(x, y)
    for key in want:
        assert got[key].shape == want[key].shape
        np.testing.assert_array_equal(got[key], want[key])


@pytest.mark.parametrize("length, size", [(1, 1), (10, 3), (100, 100), (64, 16), (5000, 1024)])
@pytest.mark.parametrize("share", [0.0, 0.02, 0.5, 1.0])
def test_first_true_is_nonzero_with_a_size(length, size, share):
    """The compaction's indices equal jnp.nonzero's (the reference), fill included."""
    mask = jnp.asarray(np.random.default_rng(length + size).uniform(size=length) < share)
    got = jax.jit(first_true, static_argnums=(1, 2))(mask, size, length)
    want = jnp.nonzero(mask, size=size, fill_value=length)[0]
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


def test_angle_gap_is_the_magnitude_of_the_wrapped_angle():
    a = np.concatenate([np.random.default_rng(0).uniform(-40, 40, 10_000),
                        np.pi * np.arange(-7, 8), [0.0, 1e-12, -1e-12]])
    np.testing.assert_allclose(angle_gap(jnp.asarray(a)), np.abs(wrap_angle(jnp.asarray(a))),
                               rtol=0, atol=1e-12)  # +-pi both give pi


@pytest.mark.parametrize("fill", [None, np.nan])
def test_chunked_pads_the_last_chunk_and_returns_only_the_tasks(fill):
    """Five tasks in chunks of four: the second chunk is the fifth task and three rows of
    padding, copies of the first task or `fill`; the results are the five tasks' own."""
    tasks = np.arange(10.0).reshape(5, 2)
    seen = []

    def solve(chunk):
        seen.append(chunk.copy())
        return {"sum": jnp.sum(chunk, axis=1)}

    out = chunked(solve, tasks, 4, fill=fill)
    np.testing.assert_array_equal(out["sum"], tasks.sum(1))
    assert [len(c) for c in seen] == [4, 4]
    padding = seen[1][1:]
    if fill is None:
        np.testing.assert_array_equal(padding, np.repeat(tasks[:1], 3, 0))
    else:
        assert np.isnan(padding).all()
