# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Spatial likelihood physics (free-field localisation), agreement with the direct sum, lookup caching."""

import numpy as np
import pytest
from scipy.ndimage import maximum_filter1d

from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.core.spatial_grid import GridSpec

FS = 11025.0
C = 343.0
N = 2048


def free_field(source, mics, rng, n=N, noise=0.01):
    """Broadband noise from ``source`` at ``mics`` (k, 3): exact fractional delays and 1/r, (k, n)."""
    long = 4 * n
    spec = np.fft.rfft(rng.normal(size=long))
    f = np.fft.rfftfreq(long, 1.0 / FS)
    out = []
    for m in mics:
        r = np.linalg.norm(source - m)
        out.append(np.fft.irfft(spec * np.exp(-2j * np.pi * f * r / C), long)[long // 2:long // 2 + n] / r)
    out = np.array(out)
    return out + noise * out.std() * rng.normal(size=out.shape)


GRID = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
# six microphones, not coplanar
MICS = np.array([[-1.8, -1.5, 0.3], [1.7, -1.6, 1.6], [1.5, 1.8, 0.4], [-1.6, 1.7, 1.8],
                 [0.1, 0.2, 1.9], [0.3, -0.2, 0.1]])
IDS = [f'mic{i}' for i in range(len(MICS))]


def _cell_index_3(grid, flat):
    return np.array(np.unravel_index(flat, grid.shape))


@pytest.mark.parametrize('seed', range(4))
def test_free_field_argmax_within_one_cell(seed):
    rng = np.random.default_rng(seed)
    source = rng.uniform([-1.5, -1.5, 0.3], [1.5, 1.5, 1.7])     # anywhere, not on a cell centre
    frames = free_field(source, MICS, rng)
    sl = SpatialLikelihood(GRID, FS, C)
    like = sl.compute(frames, IDS, MICS)
    assert like.dtype == np.float32 and like.shape == (GRID.n_cells,)
    true_cell = _cell_index_3(GRID, GRID.index_of(source))
    best_cell = _cell_index_3(GRID, int(np.argmax(like)))
    assert np.max(np.abs(best_cell - true_cell)) <= 1, (source, GRID.centers()[np.argmax(like)])


def test_center_response_matches_direct_per_cell_sum():
    rng = np.random.default_rng(11)
    source = np.array([0.42, -0.63, 1.07])
    frames = free_field(source, MICS[:4], rng)
    errors = []
    for oversampling in (10.0, 40.0):
        settings = LikelihoodSettings(cell_response='center', table_oversampling=oversampling)
        sl = SpatialLikelihood(GRID, FS, C, settings)
        like = sl.compute(frames, IDS[:4], MICS[:4])
        cells = np.r_[rng.choice(GRID.n_cells, 300, replace=False), np.argsort(like)[-20:]]
        direct = sl.compute_direct(frames, IDS[:4], MICS[:4], cells=cells)
        assert np.corrcoef(like[cells], direct)[0, 1] > 0.999
        errors.append(np.max(np.abs(like[cells] - direct)))
    # nearest table entry is off by <= 1 / (2 * oversampling) samples; |dE/dtau| <= pi * fs, so the
    # error is below pi / (2 * oversampling), and it shrinks as the table gets finer
    assert errors[0] < np.pi / 20 / 4
    assert errors[1] < errors[0] / 2


def test_cell_max_response_bounds_the_centre_response():
    rng = np.random.default_rng(12)
    frames = free_field(np.array([0.1, 0.2, 0.9]), MICS, rng)
    lmax = SpatialLikelihood(GRID, FS, C, LikelihoodSettings(level_background=False)).compute(frames, IDS,
                                                                                              MICS)
    lcen = SpatialLikelihood(GRID, FS, C, LikelihoodSettings(cell_response='center')).compute(frames, IDS,
                                                                                              MICS)
    # the maximum over a cell's delay span is never below its centre value
    assert np.all(lmax >= lcen - 1e-5)


def test_level_background_removes_the_span_bias_of_cells_inside_the_array():
    # no source: independent noise at every microphone.  Cells inside the array span wide delay
    # ranges for every pair, so the plain maximum over the span favours them; with the per-level
    # background the wide and narrow cells score alike.
    rng = np.random.default_rng(15)
    mics = MICS[:4]
    spans = None
    biased, unbiased = [], []
    for _ in range(4):
        frames = rng.normal(size=(4, N))
        plain = SpatialLikelihood(GRID, FS, C, LikelihoodSettings(level_background=False))
        lp = plain.compute(frames, IDS[:4], mics)
        lb = SpatialLikelihood(GRID, FS, C).compute(frames, IDS[:4], mics)
        if spans is None:
            # a cell's mean level over the pairs (the level index is its span's quantised width)
            spans = np.mean([e.index // e.n_table for e in plain._lookups.values()], axis=0)
            wide = spans >= np.percentile(spans, 90)
            narrow = spans <= np.percentile(spans, 10)
        biased.append(lp[wide].mean() - lp[narrow].mean())
        unbiased.append(lb[wide].mean() - lb[narrow].mean())
    # measured: the plain response favours the wide cells by 0.003-0.006 in every packet (reverberation
    # raises that to ~0.05 per pair, see the module docstring); corrected, the mean offset is ~0
    assert min(biased) > 0
    assert abs(np.mean(unbiased)) < 0.3 * np.mean(biased)


def test_lookup_rebuilds_only_for_the_moved_microphone():
    rng = np.random.default_rng(13)
    mics = MICS[:4].copy()
    ids = IDS[:4]
    frames = free_field(np.array([0.0, 0.5, 1.0]), mics, rng)
    sl = SpatialLikelihood(GRID, FS, C, LikelihoodSettings(move_tolerance=0.005))
    sl.compute(frames, ids, mics)
    assert sl.n_lookup_rebuilds == 6
    index_before = {k: sl._lookups[k].index for k in sl.cached_pairs}
    sl.compute(frames, ids, mics + 0.001)                 # within tolerance: nothing rebuilt
    assert sl.n_lookup_rebuilds == 6
    moved = mics.copy()
    moved[2] += [0.02, 0.0, 0.0]                          # mic2 moves 2 cm: its 3 pairs only
    sl.compute(frames, ids, moved)
    assert sl.n_lookup_rebuilds == 9
    for key in sl.cached_pairs:
        same = sl._lookups[key].index is index_before[key]
        assert same == ('mic2' not in key), key
    # channel order does not matter for the cache (pairs are keyed and oriented by id)
    order = [3, 1, 0, 2]
    again = sl.compute(frames[order], [ids[i] for i in order], moved[order])
    assert sl.n_lookup_rebuilds == 9
    np.testing.assert_allclose(again, sl.compute(frames, ids, moved), atol=1e-6)


@pytest.mark.parametrize('cell_response', ['max', 'center'])
def test_pairs_built_together_equal_pairs_built_alone(cell_response):
    """The batched build shares each microphone's distances between its pairs: same indices as one by one."""
    rng = np.random.default_rng(5)
    mics = rng.uniform(GRID.min, GRID.max, (5, 3))
    mics[4] = mics[1]   # two microphones at one place share a slot
    sl = SpatialLikelihood(GRID, FS, C, LikelihoodSettings(cell_response=cell_response))
    requests = [(mics[a], mics[b]) for a in range(5) for b in range(a + 1, 5) if a != 1 or b != 4]
    together = sl._build_lookups(requests)
    for (pa, pb), lookup in zip(requests, together):
        alone = sl._build_lookups([(pa, pb)])[0]
        assert lookup.index.dtype == alone.index.dtype
        np.testing.assert_array_equal(lookup.index, alone.index)
        layout = (alone.n_table, alone.n_levels, alone.level_step)
        assert (lookup.n_table, lookup.n_levels, lookup.level_step) == layout
        # and each entry is the nearest table entry of the cell centre's delay (level 0 with 'center')
        if cell_response == 'center':
            centres = GRID.centers()
            tau = (np.linalg.norm(centres - pb, axis=1) - np.linalg.norm(centres - pa, axis=1)) / C
            expect = np.rint((tau + lookup.max_delay) * (lookup.n_table - 1) / (2 * lookup.max_delay))
            assert np.max(np.abs(lookup.index - expect)) <= 1
    assert sl.n_lookup_rebuilds == 2 * len(requests)


def test_position_sigma_weights():
    rng = np.random.default_rng(14)
    frames = free_field(np.array([0.0, 0.0, 1.0]), MICS[:3], rng)
    sl = SpatialLikelihood(GRID, FS, C)
    sl.compute(frames, IDS[:3], MICS[:3], position_sigmas=[0.0, 0.0, 0.05])
    w = dict(zip(sl.last_pair_ids, sl.last_pair_weights))
    assert w[('mic0', 'mic1')] == pytest.approx(1.0)
    # sigma_tau = 5 cm / c against tau_res = 1 / (2 * 5512.5 Hz)
    ratio = (0.05 / C) / (1.0 / FS)
    assert w[('mic0', 'mic2')] == pytest.approx(1.0 / (1.0 + ratio ** 2))
    assert w[('mic1', 'mic2')] == pytest.approx(w[('mic0', 'mic2')])
    sl2 = SpatialLikelihood(GRID, FS, C, pair_weights={('mic1', 'mic0'): 0.0})
    sl2.compute(frames, IDS[:3], MICS[:3])
    assert dict(zip(sl2.last_pair_ids, sl2.last_pair_weights))[('mic0', 'mic1')] == 0.0


def test_two_d_grid_localises_in_plane():
    grid = GridSpec([-2.0, -2.0, 1.0], [2.0, 2.0, 1.0], 0.05)
    mics = np.array([[-1.5, -1.5, 1.0], [1.5, -1.4, 1.0], [1.4, 1.6, 1.0], [-1.5, 1.5, 1.0]])
    rng = np.random.default_rng(15)
    source = np.array([0.63, -0.38, 1.0])
    like = SpatialLikelihood(grid, FS, C).compute(free_field(source, mics, rng), IDS[:4], mics)
    best = grid.centers()[np.argmax(like)]
    assert np.linalg.norm(best[:2] - source[:2]) <= 0.05 * np.sqrt(2)


def test_degenerate_pairs_are_dropped_and_reported():
    rng = np.random.default_rng(16)
    mics = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    frames = free_field(np.array([0.5, 1.0, 1.0]), mics, rng)
    sl = SpatialLikelihood(GRID, FS, C)
    sl.compute(frames, ['a', 'b', 'c'], mics)
    assert [(a, b) for a, b, _ in sl.last_dropped_pairs] == [('a', 'b')]
    assert sorted(sl.last_pair_ids) == [('a', 'c'), ('b', 'c')]
    with pytest.raises(ValueError, match='no usable microphone pair'):
        sl.compute(frames[:2], ['a', 'b'], mics[:2])


def test_bad_input_is_rejected_clearly():
    sl = SpatialLikelihood(GRID, FS, C)
    frames = np.zeros((2, 256))
    with pytest.raises(ValueError, match='positions'):
        sl.compute(frames, ['a', 'b'], np.array([[0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(ValueError, match='unique microphone ids'):
        sl.compute(frames, ['a', 'a'], np.eye(3)[:2])
    with pytest.raises(ValueError, match='position_sigmas'):
        sl.compute(frames, ['a', 'b'], np.eye(3)[:2], position_sigmas=[0.0, -1.0])
    # silence: a finite, all-zero likelihood
    like = sl.compute(frames, ['a', 'b'], np.eye(3)[:2])
    assert np.all(like == 0.0)


@pytest.mark.parametrize('threads', [2, 3])
def test_threaded_gather_is_bit_identical(threads):
    """Cells split between gather threads sum their pairs in the same order: the same float32 bits."""
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 3.3], 0.1)      # 52 800 cells: room for 3 ranges
    rng = np.random.default_rng(21)
    frames = free_field(np.array([0.3, -0.4, 1.2]), MICS, rng)
    one = SpatialLikelihood(grid, FS, C).compute(frames, IDS, MICS)
    several = SpatialLikelihood(grid, FS, C, LikelihoodSettings(gather_threads=threads))
    out = several.compute(frames, IDS, MICS)
    assert several._gather.threads == threads
    assert out.tobytes() == one.tobytes()
    for _ in range(2):
        assert several.compute(frames, IDS, MICS).tobytes() == one.tobytes()


@pytest.mark.parametrize('n, step, n_levels', [(2000, 9, 16), (3826, 14, 15), (30, 39, 4), (7, 1, 1)])
def test_level_tables_are_the_max_filters_of_level_zero(n, step, n_levels):
    raw = np.random.default_rng(n).normal(size=n).astype(np.float32)
    sl = SpatialLikelihood(GRID, FS, C, LikelihoodSettings(level_background=False))
    (stacked,) = sl.level_tables([raw], [(0.01, n, 1.0, step, n_levels)])
    levels = stacked.reshape(n_levels, n)
    for j in range(n_levels):
        np.testing.assert_array_equal(levels[j], maximum_filter1d(raw, 2 * j * step + 1, mode='nearest'))
