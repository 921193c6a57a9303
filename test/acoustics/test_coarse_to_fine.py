# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Coarse-to-fine likelihood: block layout, exact refined cells, the full path's bits when all is refined."""

import numpy as np
import pytest

from dynarray_ros.acoustics.coarse_to_fine import (BlockMeasurement, coarse_grid, CoarseToFineLikelihood,
                                                   fuse_blocks, likelihood_for)
from dynarray_ros.acoustics.evidence_grid import EvidenceGrid
from dynarray_ros.acoustics.source_extraction import ExtractionSettings
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec

FS = 11025.0
C = 343.0
N = 2048
# 20 x 20 x 14 cells: blocks of 2 x 2 x 2
GRID = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.8], 0.2)
MICS = np.array([[-1.8, -1.5, 0.3], [1.7, -1.6, 1.6], [1.5, 1.8, 0.4], [-1.6, 1.7, 1.8], [0.1, 0.2, 1.9]])
IDS = [f'mic{i}' for i in range(len(MICS))]
SOURCE = np.array([0.43, -0.61, 1.12])


def free_field(source, mics, rng, n=N, noise=0.05):
    """Broadband noise from ``source`` at ``mics`` (k, 3): exact fractional delays and 1/r, (k, n)."""
    long = 4 * n
    spec = np.fft.rfft(rng.normal(size=long))
    f = np.fft.rfftfreq(long, 1.0 / FS)
    out = np.array([np.fft.irfft(spec * np.exp(-2j * np.pi * f * np.linalg.norm(source - m) / C),
                                 long)[long // 2:long // 2 + n] / np.linalg.norm(source - m) for m in mics])
    return out + noise * out.std() * rng.normal(size=out.shape)


def localizer(**settings):
    return SourceLocalizer(GRID, FS, C, likelihood=LikelihoodSettings(**settings),
                           extraction=ExtractionSettings(every_packet=False))


def known(mics):
    return {n: KnownMicrophone(n, i, mics[i], 0.005) for i, n in enumerate(IDS)}


def test_block_grid_of_even_grids_only():
    coarse, factors = coarse_grid(GRID)
    assert factors == (2, 2, 2) and coarse.shape == (10, 10, 7) and coarse.resolution == 0.4
    # a block's centre is the mean of its cells' centres
    np.testing.assert_allclose(coarse.axis_centers(2)[:2], GRID.axis_centers(2)[:4].reshape(2, 2).mean(1))
    layer = GridSpec([-2.0, -2.0, 1.0], [2.0, 2.0, 1.0], 0.2)
    assert coarse_grid(layer)[1] == (2, 2, 1) and coarse_grid(layer)[0].is_2d
    assert coarse_grid(GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 3.0], 0.2)) is None     # 15 z cells
    assert coarse_grid(GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 0.2], 0.2)) is None     # one thick cell
    assert isinstance(likelihood_for(GRID, FS, C, LikelihoodSettings(coarse_min_cells=0)),
                      CoarseToFineLikelihood)
    assert isinstance(likelihood_for(GRID, FS, C, LikelihoodSettings()), SpatialLikelihood)   # small grid
    assert isinstance(likelihood_for(GRID, FS, C, LikelihoodSettings(coarse_to_fine=False,
                                                                     coarse_min_cells=0)), SpatialLikelihood)
    with pytest.raises(ValueError, match='no blocks'):
        CoarseToFineLikelihood(GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 3.0], 0.2), FS)


def test_every_block_refined_gives_the_full_paths_log_odds_bit_for_bit():
    rng = np.random.default_rng(3)
    full = localizer(coarse_to_fine=False)
    blocks = localizer(coarse_min_cells=0, refine_fraction=1.0)
    assert isinstance(blocks.likelihood, CoarseToFineLikelihood)
    mics = MICS.copy()
    for k in range(6):
        if k == 3:
            mics[0] += [0.05, 0.0, 0.0]        # a moved microphone: its pairs' lookups and rows rebuilt
        frames = free_field(SOURCE, mics, rng)
        a = full.process_packet(frames, IDS, 0.1 * k, known(mics))
        b = blocks.process_packet(frames, IDS, 0.1 * k, known(mics))
        assert b.stats['refined_cells'] == GRID.n_cells
        assert a.stats['likelihood_median'] == b.stats['likelihood_median']
        np.testing.assert_array_equal(full.evidence.log_odds, blocks.evidence.log_odds)
    assert blocks.counters['lookup_rebuilds'] == full.counters['lookup_rebuilds']


def test_refined_cells_are_exact_and_the_others_take_their_blocks_value():
    rng = np.random.default_rng(5)
    frames = free_field(SOURCE, MICS, rng)
    sl = CoarseToFineLikelihood(GRID, FS, C, LikelihoodSettings(refine_fraction=0.1, coarse_min_cells=0))
    exact = SpatialLikelihood(GRID, FS, C).compute(frames, IDS, MICS)
    m = sl.compute(frames, IDS, MICS)
    assert isinstance(m, BlockMeasurement) and 0 < m.cells.size < GRID.n_cells
    np.testing.assert_array_equal(m.values, exact[m.cells])
    everywhere = m.at(np.arange(GRID.n_cells))
    np.testing.assert_array_equal(everywhere[m.cells], exact[m.cells])
    others = np.setdiff1d(np.arange(GRID.n_cells), m.cells)
    block, _ = sl.layout.block_of(others)
    np.testing.assert_array_equal(everywhere[others], m.coarse[block])
    assert m.max == everywhere.max() and m.min == everywhere.min()
    for cells in (slice(3, None, 7), slice(3, None, 7), slice(0, None, 2)):    # the second one kept
        assert m.median(cells) == float(np.median(everywhere[cells]))
    # the source's cell is refined and holds the measurement's peak
    assert GRID.index_of(SOURCE) in m.cells
    assert np.linalg.norm(GRID.centers_of([np.argmax(everywhere)])[0] - SOURCE) < 1.5 * GRID.resolution


def test_refined_blocks_follow_the_packet_and_the_evidence():
    sl = CoarseToFineLikelihood(GRID, FS, C, LikelihoodSettings(refine_fraction=0.05, coarse_min_cells=0))
    coarse = np.linspace(0.0, 1.0, sl.coarse_grid.n_cells, dtype=np.float32)
    wanted = sl.select(coarse, None)
    assert wanted[-1] and not wanted[0]
    assert abs(wanted.mean() - 0.05) < 0.01
    evidence = EvidenceGrid(GRID)
    evidence.log_odds[7] = 10.0                 # one hot cell in block 0 (the lowest coarse value)
    evidence.log_odds[GRID.n_cells // 2] = 4.0  # below refine_evidence (0.5) of the peak
    wanted = sl.select(coarse, evidence)
    assert wanted[sl.layout.block_of(np.array([7]))[0][0]]
    assert not wanted[sl.layout.block_of(np.array([GRID.n_cells // 2]))[0][0]]


def test_block_update_equals_the_update_of_the_measurement_it_stands_for():
    rng = np.random.default_rng(8)
    frames = free_field(SOURCE, MICS, rng)
    sl = CoarseToFineLikelihood(GRID, FS, C, LikelihoodSettings(refine_fraction=0.2, coarse_min_cells=0))
    a, b = EvidenceGrid(GRID, forgetting=0.1), EvidenceGrid(GRID, forgetting=0.1)
    for _ in range(3):
        m = sl.compute(frames, IDS, MICS, evidence=a)
        # the block maxima followed through the updates are those of the grid
        truth = a.log_odds.reshape(10, 2, 10, 2, 7, 2).max(axis=(1, 3, 5)).ravel()
        np.testing.assert_array_equal(sl.peaks.values, truth)
        assert fuse_blocks(a, m)
        assert b.update(m.at(np.arange(GRID.n_cells)))
        np.testing.assert_array_equal(a.log_odds, b.log_odds)
    assert a.n_updates == b.n_updates == 3


def test_flat_block_measurement_adds_nothing():
    sl = CoarseToFineLikelihood(GRID, FS, C, LikelihoodSettings(coarse_min_cells=0))
    flat = BlockMeasurement(np.full(sl.coarse_grid.n_cells, 0.25, dtype=np.float32), np.zeros(0, np.intp),
                            np.zeros(0, np.intp), np.zeros(0, np.float32), sl.layout)
    ev = EvidenceGrid(GRID)
    assert not fuse_blocks(ev, flat)
    assert ev.n_flat == 1 and not ev.log_odds.any()


def test_one_layer_grid_localizes_with_blocks():
    layer = GridSpec([-2.0, -2.0, 1.1], [2.0, 2.0, 1.1], 0.1)
    rng = np.random.default_rng(2)
    source = np.array([0.52, -0.47, 1.1])
    loc = SourceLocalizer(layer, FS, C, likelihood=LikelihoodSettings(coarse_min_cells=0),
                          extraction=ExtractionSettings(every_packet=False))
    for k in range(4):
        r = loc.process_packet(free_field(source, MICS, rng), IDS, 0.1 * k, known(MICS))
        assert r.used and 0 < r.stats['refined_cells'] < layer.n_cells
    best = loc.sources()[0]
    assert np.linalg.norm(best.centroid[:2] - source[:2]) < 2 * layer.resolution


def test_packets_of_few_pairs_are_computed_at_full_resolution():
    rng = np.random.default_rng(4)
    full, blocks = localizer(coarse_to_fine=False), localizer(coarse_min_cells=0)
    two = {n: m for n, m in known(MICS).items() if n in IDS[:2]}
    for k in range(3):
        frames = free_field(SOURCE, MICS, rng)
        a = full.process_packet(frames, IDS, 0.1 * k, two)
        b = blocks.process_packet(frames, IDS, 0.1 * k, two)
        assert a.stats['n_pairs'] == b.stats['n_pairs'] == 1 and b.stats['refined_cells'] is None
    np.testing.assert_array_equal(full.evidence.log_odds, blocks.evidence.log_odds)
    assert blocks.likelihood.last_pair_ids == [('mic0', 'mic1')]


def test_deferred_block_log_odds_equal_adding_each_packet_at_once():
    """Blocks' log-odds held per block until read: the eager sums up to float64 rounding, peaks too."""
    rng = np.random.default_rng(9)
    settings = LikelihoodSettings(refine_fraction=0.1, coarse_min_cells=0)
    sl, eager_sl = (CoarseToFineLikelihood(GRID, FS, C, settings) for _ in range(2))
    lazy, eager = EvidenceGrid(GRID, forgetting=0.05), EvidenceGrid(GRID, forgetting=0.05)
    other, reference = EvidenceGrid(GRID), EvidenceGrid(GRID)
    for k in range(6):
        frames = free_field(SOURCE + 0.2 * rng.normal(size=3), MICS, rng)
        m = sl.compute(frames, IDS, MICS, evidence=lazy)
        e = eager_sl.compute(frames, IDS, MICS, evidence=eager)
        e._deferred = None                        # the eager path: every block added to its cells at once
        assert fuse_blocks(lazy, m) and fuse_blocks(eager, e)
        assert sl.deferred.pending
        if k == 3:                                # the same likelihood fuses into another grid once
            o = sl.compute(frames, IDS, MICS, evidence=other)
            alone = BlockMeasurement(o.coarse.copy(), o.blocks.copy(), o.cells.copy(), o.values.copy(),
                                     sl.layout)
            assert fuse_blocks(other, o) and fuse_blocks(reference, alone)
    assert not np.array_equal(lazy.stored_log_odds, eager.stored_log_odds)   # something was deferred
    scale = np.abs(eager.log_odds).max()
    np.testing.assert_allclose(lazy.log_odds, eager.log_odds, rtol=0, atol=1e-12 * scale)
    truth = lazy.log_odds.reshape(10, 2, 10, 2, 7, 2).max(axis=(1, 3, 5)).ravel()
    np.testing.assert_allclose(sl.peaks.values, truth, rtol=0, atol=1e-12 * scale)
    assert not sl.deferred.pending
    # the other grid holds only its own packet's log-odds
    np.testing.assert_array_equal(other.log_odds, reference.log_odds)


@pytest.mark.parametrize('coarse_levels', [1, 3, 8])
def test_blocks_have_at_most_coarse_max_levels_and_the_cells_keep_theirs(coarse_levels):
    rng = np.random.default_rng(12)
    settings = LikelihoodSettings(coarse_min_cells=0, coarse_max_levels=coarse_levels, refine_fraction=1.0)
    blocks, full = localizer(**vars(settings)), localizer(coarse_to_fine=False)
    for k in range(2):
        frames = free_field(SOURCE, MICS, rng)
        blocks.process_packet(frames, IDS, 0.1 * k, known(MICS))
        full.process_packet(frames, IDS, 0.1 * k, known(MICS))
    sl = blocks.likelihood
    assert sl.settings == settings                 # the settings as given, not the blocks' capped copy
    assert max(e.n_levels for e, _ in sl.last_pair_tables) <= coarse_levels
    # every block refined: the cells' log-odds are the full path's whatever the blocks' levels
    np.testing.assert_array_equal(blocks.evidence.log_odds, full.evidence.log_odds)


def test_both_paths_share_one_ego_noise_notch():
    """Packets of the robot pair alone go the fine way, larger ones the coarse way: one notch sees them all,
    so the pair's mean prominence (the fusion's ego-noise diagnostic) counts every robot-only packet."""
    lags = {('mic0', 'mic1'): [0.0]}
    sl = CoarseToFineLikelihood(GRID, FS, C, LikelihoodSettings(coarse_min_cells=0), ego_lags=lags)
    assert sl.ego_notch is sl.fine.ego_notch is sl.coarse.ego_notch
    rng = np.random.default_rng(6)
    for _ in range(3):
        sl.compute(free_field(SOURCE, MICS[:2], rng), IDS[:2], MICS[:2])      # one pair: full resolution
    assert sl.ego_notch.n_notched == 3 and list(sl.ego_notch.prominence) == [('mic0', 'mic1')]
