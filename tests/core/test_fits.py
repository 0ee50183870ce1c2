"""Jump detection between consecutive samples (training rays, tracked trajectories)."""

import numpy as np
import pytest

from coin_jax.core.fits import JUMP_FLOOR, JUMP_RATIO, find_jumps


def _jumps_one_by_one(sigma, window):
    """The definition, move by move: the median of the up to `window` moves on each side."""
    diffs = np.abs(np.diff(sigma, axis=0))
    out = []
    for k in range(len(diffs)):
        near = np.concatenate([diffs[max(0, k - window):k], diffs[k + 1:k + 1 + window]])
        local = np.median(near, axis=0) if len(near) else np.zeros(sigma.shape[1])
        if np.any(diffs[k] > JUMP_RATIO * local + JUMP_FLOOR):
            out.append(k + 1)
    return out


@pytest.mark.parametrize("seed", range(40))
def test_find_jumps_is_the_median_rule_move_by_move(seed):
    """Short and long series, ties, NaN samples and every window give the definition's jumps."""
    rng = np.random.default_rng(seed)
    samples, dims, window = int(rng.integers(1, 60)), int(rng.integers(1, 6)), int(rng.integers(1, 9))
    sigma = np.cumsum(rng.normal(0, 0.01, (samples, dims)), 0)
    for k in rng.integers(0, samples, 3):
        sigma[k:] += rng.normal(0, 1, dims)  # the family changes at k
    if seed % 4 == 1:
        sigma[rng.integers(0, samples)] = np.nan
    if seed % 4 == 2:
        sigma = np.round(sigma, 1)  # equal moves: medians of ties
    assert find_jumps(sigma, window) == _jumps_one_by_one(sigma, window)


def test_a_step_is_a_jump_and_a_smooth_ramp_is_not():
    ramp = np.linspace(0, 1, 50)[:, None] * np.ones((1, 3))
    assert find_jumps(ramp) == []
    step = ramp.copy()
    step[20:, 1] += 0.5
    assert find_jumps(step) == [20]
