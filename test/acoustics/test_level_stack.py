# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Cell-width levels: the bits of max-filtering each table on its own, background shift, in-place output."""

import numpy as np
import pytest
from scipy.ndimage import maximum_filter1d

from dynarray_ros.acoustics.level_stack import BACKGROUND_SAMPLE, LevelStacker

LAYOUTS = [(2000, 4, 15), (3826, 5, 14), (2224, 4, 16), (2000, 39, 16), (3000, 2, 14), (30, 39, 4), (7, 1, 1),
           (51, 25, 3), (2500, 1, 5)]


def _reference(raw, step, n_levels, background):
    levels = np.stack([maximum_filter1d(raw, 2 * j * step + 1, mode='nearest') for j in range(n_levels)])
    if background and n_levels > 1:
        sample = levels[:, ::max(1, raw.size // BACKGROUND_SAMPLE)]
        mid = sample.shape[1] // 2
        med = np.partition(sample, mid, axis=1)[:, mid]
        levels[1:] -= (med[1:] - med[0])[:, None]
    return levels.ravel()


@pytest.mark.parametrize('background', [False, True])
@pytest.mark.parametrize('dtype', [np.float32, np.float64])
def test_levels_are_each_tables_max_filters_bit_for_bit(background, dtype):
    rng = np.random.default_rng(3)
    raws = [rng.normal(size=n).astype(dtype) for n, _, _ in LAYOUTS]
    layouts = [(step, levels) for _, step, levels in LAYOUTS]
    stacker = LevelStacker()
    for _ in range(2):                            # the scratch reused on the next packet
        got = stacker.stack(raws, layouts, background)
        for raw, (step, levels), stack in zip(raws, layouts, got):
            assert stack.dtype == dtype
            assert stack.tobytes() == _reference(raw, step, levels, background).tobytes()


def test_levels_are_written_into_the_given_arrays():
    rng = np.random.default_rng(4)
    raws = [rng.normal(size=n).astype(np.float32) for n in (2000, 2400, 300)]
    layouts = [(4, 15), (5, 14), (3, 1)]
    vector = np.zeros(sum(r.size * lv for r, (_, lv) in zip(raws, layouts)) + 10, dtype=np.float32)
    outs, start = [], 0
    for raw, (_, levels) in zip(raws, layouts):
        outs.append(vector[start:start + raw.size * levels])
        start += raw.size * levels
    got = LevelStacker().stack(raws, layouts, True, outs)
    assert all(g is o for g, o in zip(got, outs))
    for raw, (step, levels), out in zip(raws, layouts, outs):
        assert out.tobytes() == _reference(raw, step, levels, True).tobytes()
    assert not vector[start:].any()               # nothing written beyond the tables
