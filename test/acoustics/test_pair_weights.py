# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Pair weights from full microphone position covariances: the delay variance along the cell directions."""

import numpy as np
import pytest

from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.acoustics.spatial_likelihood import delay_variances, SpatialLikelihood
from dynarray_ros.core.microphone import KnownMicrophone
from test_spatial_likelihood import C, free_field, FS, GRID, IDS, MICS


def _weights(sl):
    return dict(zip(sl.last_pair_ids, sl.last_pair_weights))


def test_isotropic_covariances_give_the_numbers_of_the_sigmas():
    rng = np.random.default_rng(3)
    frames = free_field(np.array([0.2, -0.3, 1.0]), MICS[:4], rng)
    sigmas = np.array([0.0, 0.01, 0.03, 0.05])
    a, b = SpatialLikelihood(GRID, FS, C), SpatialLikelihood(GRID, FS, C)
    la = a.compute(frames, IDS[:4], MICS[:4], position_sigmas=sigmas)
    lb = b.compute(frames, IDS[:4], MICS[:4], position_sigmas=np.eye(3) * sigmas[:, None, None] ** 2)
    np.testing.assert_array_equal(a.last_pair_weights, b.last_pair_weights)
    np.testing.assert_array_equal(la, lb)


def test_delay_variance_is_the_covariance_along_the_cell_directions():
    cells = GRID.centers()[::37]
    mic = np.array([[0.0, 0.0, -20.0]])    # far below the grid: every cell is nearly straight up
    along = np.diag([1e-6, 1e-6, 0.04 ** 2])
    across = np.diag([0.04 ** 2, 1e-6, 1e-6])
    v_along = delay_variances(mic, along[None], cells)[0]
    v_across = delay_variances(mic, across[None], cells)[0]
    assert v_along == pytest.approx(0.04 ** 2, rel=0.05)   # the error lies along the path: full effect
    assert v_across < 0.05 * 0.04 ** 2                      # across the path: hardly any delay error
    # the plain per-cell average of u^T C u
    u = (cells - mic[0]) / np.linalg.norm(cells - mic[0], axis=1)[:, None]
    assert v_along == pytest.approx(np.mean(np.einsum('ni,ij,nj->n', u, along, u)), rel=1e-12)
    assert delay_variances(mic, None, cells).tolist() == [0.0]
    # a covariance almost isotropic gives almost its variance through the cell average too
    nearly = np.eye(3) * 4e-4 + np.diag([1e-12, 0.0, 0.0])
    assert delay_variances(mic, nearly[None], cells)[0] == pytest.approx(4e-4, rel=1e-6)
    with pytest.raises(ValueError):
        delay_variances(mic, [-0.1], cells)
    with pytest.raises(ValueError):
        delay_variances(mic, np.full((1, 3, 3), np.nan), cells)


def test_a_covariance_long_across_the_paths_keeps_more_weight_than_its_worst_axis_says():
    rng = np.random.default_rng(5)
    frames = free_field(np.array([0.0, 0.0, 1.0]), MICS[:3], rng)
    flat = np.diag([1e-8, 1e-8, 0.05 ** 2])  # a microphone known well horizontally, poorly in height
    covs = np.stack([np.eye(3) * 1e-8, np.eye(3) * 1e-8, flat])
    full, worst = SpatialLikelihood(GRID, FS, C), SpatialLikelihood(GRID, FS, C)
    full.compute(frames, IDS[:3], MICS[:3], position_sigmas=covs)
    worst.compute(frames, IDS[:3], MICS[:3], position_sigmas=[1e-4, 1e-4, 0.05])
    assert _weights(worst)[('mic0', 'mic2')] < _weights(full)[('mic0', 'mic2')] < 1.0


def test_the_localizer_passes_full_covariances_to_the_pair_weights():
    rng = np.random.default_rng(6)
    frames = free_field(np.array([0.0, 0.0, 1.0]), MICS[:3], rng)
    flat = np.diag([1e-8, 1e-8, 0.05 ** 2])
    known = {n: KnownMicrophone(n, i, MICS[i], 0.0) for i, n in enumerate(IDS[:2])}
    known[IDS[2]] = KnownMicrophone.from_covariance(IDS[2], 2, MICS[2], flat)
    loc = SourceLocalizer(GRID, FS, C)
    result = loc.process_packet(frames, IDS[:3], 0.0, known)
    ref = SpatialLikelihood(GRID, FS, C)
    exact = np.zeros((3, 3))
    ref.compute(frames, IDS[:3], MICS[:3], position_sigmas=np.stack([exact, exact, flat]))
    assert result.stats['pair_weights'] == pytest.approx(_weights(ref), rel=1e-12)
    iso = {n: KnownMicrophone(n, i, MICS[i], 0.05 if i == 2 else 0.0) for i, n in enumerate(IDS[:3])}
    assert loc.process_packet(frames, IDS[:3], 1.0, iso).stats['pair_weights'][('mic0', 'mic2')] < \
        result.stats['pair_weights'][('mic0', 'mic2')]
