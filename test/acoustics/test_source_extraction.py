# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Source extraction on synthetic evidence: clusters, ranking by L_c, weighted centroids."""

from dataclasses import replace
import math

import numpy as np
import pytest

from dynarray_ros.acoustics.source_extraction import extract_sources, relative_margin, SourceCluster
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec([0.0, 0.0, 0.0], [4.0, 4.0, 2.0], 0.1)


def _blob(center, peak, width):
    d2 = np.sum((GRID.centers() - center) ** 2, axis=1)
    return peak * np.exp(-0.5 * d2 / width ** 2)


def test_two_blobs_two_clusters_ranked_by_combined_log_likelihood():
    a = np.array([1.05, 1.05, 0.95])       # cell centres: symmetric truncation, exact centroid
    b = np.array([2.95, 3.05, 1.05])
    # b has the lower peak but is wider: more combined evidence, so it ranks first
    lo = _blob(a, 10.0, 0.08) + _blob(b, 9.6, 0.4) - 1.0
    clusters = extract_sources(GRID, lo, fraction=0.9)
    assert len(clusters) == 2
    first, second = clusters
    np.testing.assert_allclose(first.centroid, b, atol=1e-9)
    np.testing.assert_allclose(second.centroid, a, atol=1e-9)
    assert first.log_likelihood > second.log_likelihood
    assert first.log_likelihood == pytest.approx(lo[first.cell_indices].sum())
    assert np.all(lo[first.cell_indices] >= 0.9 * lo.max())
    assert first.n_cells == first.cell_indices.size > second.n_cells
    assert second.peak_probability == pytest.approx(1.0 / (1.0 + np.exp(-lo.max())))


def test_off_centre_blob_centroid_within_a_fraction_of_a_cell():
    src = np.array([2.013, 1.377, 0.861])
    clusters = extract_sources(GRID, _blob(src, 5.0, 0.15))
    assert len(clusters) == 1
    assert np.linalg.norm(clusters[0].centroid - src) < 0.03


def test_low_peak_is_discarded_and_threshold_applies():
    lo = _blob(np.array([1.05, 1.05, 0.95]), 10.0, 0.1) + _blob(np.array([3.05, 3.05, 0.95]), 8.0, 0.1)
    assert len(extract_sources(GRID, lo, fraction=0.9)) == 1      # 8 < 0.9 * 10
    assert len(extract_sources(GRID, lo, fraction=0.7)) == 2
    both = extract_sources(GRID, lo, fraction=0.7)
    accepted = extract_sources(GRID, lo, fraction=0.7, min_log_likelihood=both[0].log_likelihood - 1e-9)
    assert len(accepted) == 1


def test_diagonal_neighbours_are_one_cluster():
    lo = np.zeros(GRID.n_cells)
    cells = GRID.index_of(np.array([[1.05, 1.05, 1.05], [1.15, 1.15, 1.15]]))
    lo[cells] = 1.0
    clusters = extract_sources(GRID, lo)
    assert len(clusters) == 1 and clusters[0].n_cells == 2
    np.testing.assert_allclose(clusters[0].centroid, [1.1, 1.1, 1.1])


def test_no_positive_evidence_gives_no_source():
    assert extract_sources(GRID, np.zeros(GRID.n_cells)) == []
    assert extract_sources(GRID, -np.ones(GRID.n_cells)) == []


def test_two_d_grid():
    g = GridSpec([0.0, 0.0, 1.2], [2.0, 2.0, 1.2], 0.1)
    d2 = np.sum((g.centers() - [0.55, 1.45, 1.2]) ** 2, axis=1)
    clusters = extract_sources(g, 3.0 * np.exp(-d2 / 0.02))
    assert len(clusters) == 1
    np.testing.assert_allclose(clusters[0].centroid, [0.55, 1.45, 1.2], atol=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match='shape'):
        extract_sources(GRID, np.zeros(3))
    bad = np.zeros(GRID.n_cells)
    bad[0] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        extract_sources(GRID, bad)
    with pytest.raises(ValueError, match='fraction'):
        extract_sources(GRID, np.zeros(GRID.n_cells), fraction=0.0)


def _direct_covariance(cluster, lo, about):
    """The documented covariance, by a plain sum over the cluster's cells: p ~ exp(log-odds)."""
    p = np.exp(lo[cluster.cell_indices])
    x = GRID.centers_of(cluster.cell_indices) - about
    return (p[:, None, None] * x[:, :, None] * x[:, None, :]).sum(axis=0) / p.sum() + \
        np.eye(3) * GRID.resolution ** 2 / 12.0


def test_covariance_is_the_weighted_second_moment_plus_the_cell_variance():
    c = np.array([2.02, 1.97, 1.01])
    # anisotropic blob: wider along x than along z
    d = GRID.centers() - c
    lo = 3.0 * np.exp(-0.5 * (d[:, 0] ** 2 / 0.3 ** 2 + d[:, 1] ** 2 / 0.15 ** 2 + d[:, 2] ** 2 / 0.08 ** 2))
    lo = lo - 0.5
    (cluster,) = extract_sources(GRID, lo, fraction=0.3)
    np.testing.assert_allclose(cluster.covariance, _direct_covariance(cluster, lo, cluster.centroid),
                               atol=1e-12)
    cov = cluster.covariance
    assert cov[0, 0] > cov[1, 1] > cov[2, 2] > GRID.resolution ** 2 / 12.0
    np.testing.assert_allclose(cov, cov.T)


def test_one_cell_cluster_has_the_cell_variance_and_a_refined_point_adds_its_offset():
    lo = np.full(GRID.n_cells, -1.0)
    cell = int(np.argmin(np.linalg.norm(GRID.centers() - [1.05, 1.05, 0.95], axis=1)))
    lo[cell] = 5.0
    (cluster,) = extract_sources(GRID, lo)
    np.testing.assert_allclose(cluster.covariance, np.eye(3) * 0.01 / 12.0, atol=1e-15)
    np.testing.assert_allclose(cluster.posterior_mean, cluster.centroid, atol=1e-12)
    moved = replace(cluster, centroid=cluster.centroid + [0.03, 0.0, -0.04],
                    weighted_centroid=cluster.centroid)
    expected = np.eye(3) * 0.01 / 12.0 + np.outer([0.03, 0.0, -0.04], [0.03, 0.0, -0.04])
    np.testing.assert_allclose(moved.covariance, expected, atol=1e-15)
    assert SourceCluster(np.zeros(3), 1.0, 1, 0.9, np.zeros(1, dtype=int)).covariance is None


def test_relative_margin_is_the_share_of_the_score_no_rival_reaches():
    c = SourceCluster(np.zeros(3), 10.0, 1, 0.9, np.array([0]))
    assert np.isnan(c.relative_margin)                              # not refined: nothing vouches for it
    assert replace(c, score=2.0, margin=0.5).relative_margin == pytest.approx(0.25)
    assert np.isnan(replace(c, score=0.0, margin=0.0).relative_margin)
    assert np.isnan(relative_margin(math.nan, 2.0)) and relative_margin(-0.1, 1.0) == pytest.approx(-0.1)
