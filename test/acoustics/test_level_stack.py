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
def test_levels_are_each_tables_max_filters_bit_for_bit(background):
    rng = np.random.default_rng(3)
    raws = [rng.normal(size=n).astype(np.float32) for n, _, _ in LAYOUTS]
    # ties (a quantised table: many equal entries) and a table of one entry
    raws.append(np.round(rng.normal(size=999) * 3).astype(np.float32))
    raws.append(np.float32([0.25]))
    layouts = [(step, levels) for _, step, levels in LAYOUTS] + [(7, 9), (3, 4)]
    stacker = LevelStacker()
    for _ in range(2):
        got = stacker.stack(raws, layouts, background)
        for raw, (step, levels), stack in zip(raws, layouts, got):
            assert stack.dtype == np.float32
            assert stack.tobytes() == _reference(raw, step, levels, background).tobytes()


def test_float64_tables_are_stacked_as_float32():
    raw = np.random.default_rng(8).normal(size=500)
    got = LevelStacker().stack([raw], [(6, 5)], True)[0]
    assert got.dtype == np.float32
    assert got.tobytes() == _reference(raw.astype(np.float32), 6, 5, True).tobytes()


def test_nan_spreads_as_numpy_maximum_does_and_bad_layouts_are_refused():
    raw = np.arange(40, dtype=np.float32)
    raw[10] = np.nan
    got = LevelStacker().stack([raw], [(2, 3)], False)[0].reshape(3, 40)
    # a level is NaN exactly where its window holds the NaN (numpy.maximum's rule), finite elsewhere
    for j in range(3):
        near = np.abs(np.arange(40) - 10) <= 2 * j
        np.testing.assert_array_equal(np.isnan(got[j]), near)
        clean = np.where(np.isnan(raw), -np.inf, raw)
        wide = maximum_filter1d(clean, 4 * j + 1, mode='nearest')
        np.testing.assert_array_equal(got[j][~near], wide[~near])
    with pytest.raises(ValueError, match='step'):
        LevelStacker().stack([raw], [(-1, 3)], False)
    with pytest.raises(ValueError, match='needs an out'):
        LevelStacker().stack([raw], [(2, 3)], False, [np.empty(100, dtype=np.float32)])
    with pytest.raises(TypeError, match='float32'):
        LevelStacker().stack([raw], [(2, 3)], False, [np.empty(120)])
    with pytest.raises(ValueError, match='layouts'):
        LevelStacker().stack([raw, raw], [(2, 3)], False)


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
