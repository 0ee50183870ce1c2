"""The small shared kernels of core/: block-wise vmap, compaction indices and angle gaps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from coin_jax.core.angles import angle_gap, wrap_angle
from coin_jax.core.batching import chunked, first_true, map_blocks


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
