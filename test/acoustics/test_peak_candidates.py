# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""peak_candidates: local maxima of the log-odds below the extraction's cut, away from the clusters."""

import numpy as np

from dynarray_ros.acoustics.peak_candidates import peak_candidates
from dynarray_ros.acoustics.source_extraction import extract_sources
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec(np.array([0.0, 0.0, 0.0]), np.array([3.0, 2.0, 1.0]), 0.1)


def _grid_with(peaks):
    """Log-odds (n_cells,): 1 everywhere, each ``(point (3,) m, value)`` on its cell and half on its 26."""
    lo = np.ones(GRID.shape)
    for point, value in peaks:
        i, j, k = np.unravel_index(GRID.index_of(np.array([point]))[0], GRID.shape)
        block = lo[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2, max(k - 1, 0):k + 2]
        np.maximum(block, value / 2, out=block)
        lo[i, j, k] = value
    return lo.ravel()


def _centres(clusters):
    return [np.round(c.centroid, 2).tolist() for c in clusters]


def test_maxima_away_from_the_clusters_and_above_the_fraction_are_one_cell_candidates():
    lo = _grid_with([((0.55, 0.55, 0.55), 10.0), ((2.05, 1.45, 0.35), 7.0), ((1.45, 0.45, 0.65), 6.0),
                     ((0.75, 0.55, 0.55), 9.5), ((2.55, 0.35, 0.45), 4.0)])
    clusters = extract_sources(GRID, lo, 0.9)
    assert len(clusters) == 2          # 10 and 9.5 (0.2 m apart); the rest are below 0.9 of the peak
    out = peak_candidates(GRID, lo, clusters, fraction=0.5, reach=0.3, limit=8, searched=0.7)
    # 7 and 6 are candidates, highest first; 4 is below half the peak
    assert _centres(out) == [[2.05, 1.45, 0.35], [1.45, 0.45, 0.65]]
    assert [c.n_cells for c in out] == [1, 1] and [c.log_likelihood for c in out] == [7.0, 6.0]
    cells = GRID.index_of(np.array([[2.05, 1.45, 0.35], [1.45, 0.45, 0.65]]))
    assert [int(c.cell_indices[0]) for c in out] == list(cells)
    assert _centres(peak_candidates(GRID, lo, clusters, 0.5, 0.3, limit=1)) == [[2.05, 1.45, 0.35]]
    assert peak_candidates(GRID, lo, clusters, 0.5, 0.3, limit=0) == []
    assert len(peak_candidates(GRID, lo, clusters, 0.35, 0.3, limit=8)) == 3


def test_a_maximum_within_reach_of_a_cluster_or_of_a_higher_candidate_is_left_out():
    lo = _grid_with([((0.55, 0.55, 0.55), 10.0), ((0.85, 0.55, 0.55), 7.0),
                     ((2.05, 1.45, 0.35), 7.0), ((2.05, 1.15, 0.35), 6.0)])
    clusters = extract_sources(GRID, lo, 0.9)
    # 0.3 m from the cluster's cell; 6.0 is 0.3 m from the 7.0 candidate
    assert _centres(peak_candidates(GRID, lo, clusters, 0.5, 0.35, 8, searched=0.7)) == [[2.05, 1.45, 0.35]]
    # a smaller reach lets the nearer maxima in (but never within two cells of each other)
    assert len(peak_candidates(GRID, lo, clusters, 0.5, 0.25, 8, searched=0.7)) == 3
    assert len(peak_candidates(GRID, lo, [], 0.5, reach=0.0, limit=8)) == 4


def test_nothing_on_an_empty_or_negative_grid():
    assert peak_candidates(GRID, np.zeros(GRID.n_cells), [], 0.5, 0.3, 8) == []
    assert peak_candidates(GRID, -np.ones(GRID.n_cells), [], 0.5, 0.3, 8) == []


def test_a_maximum_near_a_cluster_but_below_the_searched_fraction_is_a_candidate():
    lo = _grid_with([((0.55, 0.55, 0.55), 10.0), ((0.85, 0.55, 0.55), 6.0), ((0.75, 0.55, 0.55), 1.0)])
    clusters = extract_sources(GRID, lo, 0.9)
    assert peak_candidates(GRID, lo, clusters, 0.5, reach=0.35, limit=8, searched=0.5) == []
    assert _centres(peak_candidates(GRID, lo, clusters, 0.5, reach=0.35, limit=8, searched=0.7)) == \
        [[0.85, 0.55, 0.55]]
