# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The pattern fit of marker corners (pixels, model, fit) and the bit-cell decoding of small tags."""

import cv2
import numpy as np
import pytest

from dynarray_ros.core.geometry import Transform
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.corner_refinement import refine_corners_edge
from dynarray_ros.vision.dictionaries import get_dictionary, marker_black_cells
from dynarray_ros.vision.marker_decoding import border_contrast, CellModel, decode_quad_model, read_marker
from dynarray_ros.vision.pattern_fit import (marker_pixels, PatternModel, quiet_zone_thirds,
                                             refine_corners_model)

CAMERA = CameraModel.from_fov(640, 480, 60.0)
DICTIONARY = 'DICT_4X4_50'
N_CELLS = 6


def small_tag(distance, marker_id=7, seed=0, yaw_deg=20.0):
    """A render of one 12 cm tag facing the camera at ``distance`` m: (grey image, true corners (4, 2))."""
    R = np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))[0]
    placement = MarkerPlacement(marker_id, Transform(R, np.array([0.03, -0.02, distance])), 0.12)
    opts = RenderOptions(defocus_sigma_px=0.6, read_noise=0.004, background='uniform')
    res = render_scene(CAMERA, [placement], DICTIONARY, opts, np.random.default_rng(seed))
    return res.gray, res.true_corners[marker_id]


@pytest.fixture(scope='module')
def tag():
    return small_tag(3.5)  # about 19 px per side, 3 px per cell


def test_pattern_fit_lands_on_the_true_corners_from_a_shifted_start(tag):
    gray, truth = tag
    cells = marker_black_cells(get_dictionary(DICTIONARY), 7, N_CELLS)
    start = truth + np.array([[0.4, -0.3], [-0.3, 0.35], [0.3, 0.3], [-0.4, -0.2]])
    q, info = refine_corners_model(gray.astype(np.float64), start, cells, return_info=True)
    assert info['accepted'] and info['outliers'] >= 0 and 0.2 < info['sigma'] < 4.0
    assert info['contrast'] > 100.0 and info['rms'] < info['contrast'] / 10.0
    assert np.abs(q - truth).max() < 0.1 < np.abs(start - truth).max()
    # the wrong pattern (another id) does not fit: rejected or clearly worse
    other = marker_black_cells(get_dictionary(DICTIONARY), 8, N_CELLS)
    q_other, info_other = refine_corners_model(gray.astype(np.float64), start, other, return_info=True)
    assert not info_other['accepted'] or info_other['rms'] > 2.0 * info['rms']


def test_pattern_fit_keeps_the_start_where_it_cannot_fit(tag):
    gray, truth = tag
    cells = marker_black_cells(get_dictionary(DICTIONARY), 7, N_CELLS)
    blank = np.full_like(gray, 128)
    q, info = refine_corners_model(blank, truth, cells, return_info=True)
    assert not info['accepted']
    np.testing.assert_array_equal(q, truth)
    # cut by the image border, degenerate or not finite: no pixels to fit
    assert marker_pixels(gray, truth - truth.min(axis=0) - 12.0, N_CELLS, 0.5, 1.0) is None
    assert marker_pixels(gray, np.full((4, 2), 100.0), N_CELLS, 0.5, 1.0) is None
    assert marker_pixels(gray, np.where(np.eye(4, 2) > 0, np.nan, truth), N_CELLS, 0.5, 1.0) is None
    with pytest.raises(ValueError, match='channels'):
        refine_corners_model(gray, truth, cells, channels=np.zeros((4, 4), dtype=np.int64))


def test_marker_pixels_group_the_sites_and_the_quiet_zone_thirds_partition_the_margin(tag):
    gray, truth = tag
    sites = np.indices(gray.shape).sum(axis=0) % 2  # a checkerboard of two filter sites
    px = marker_pixels(gray, truth, N_CELLS, 0.5, 1.0, channels=sites)
    assert len(px.members) == 2 and px.site_count.sum() == len(px.obs)
    assert np.all(np.diff(px.site) >= 0)
    for j, sl in enumerate(px.members):
        assert np.all(px.site[sl] == j)
    # inside the quad margin_cells 0.5 around the start corners
    assert px.uv0.min() >= -0.5 and px.uv0.max() <= N_CELLS + 0.5
    bands = quiet_zone_thirds(px.uv0, N_CELLS)
    assert len(bands) == 12
    covered = np.sum(bands, axis=0)
    outside = np.any((px.uv0 < 0) | (px.uv0 > N_CELLS), axis=1)
    np.testing.assert_array_equal(covered, outside.astype(int))


def test_pattern_model_keeps_its_last_pass_per_parameters_and_weights(tag):
    gray, truth = tag
    cells = marker_black_cells(get_dictionary(DICTIONARY), 7, N_CELLS).astype(np.float64)
    c0 = np.asarray(truth, dtype=np.float64)
    model = PatternModel(marker_pixels(gray.astype(np.float64), c0, N_CELLS, 0.5, 1.0), cells, c0)
    p = np.r_[np.zeros(8), np.log(0.8)]
    first = model.forward(p)
    assert model.forward(p.copy()) is first  # same parameters and weights: no second pass
    r = model.residuals(p).copy()
    model.weights = np.where(np.arange(len(r)) % 2 == 0, 1.0, 0.0)
    again = model.forward(p)
    assert again is not first
    np.testing.assert_array_equal(again['r'][1::2], 0.0)
    # the Jacobian holds the levels (Kaufman's approximation) while central differences of the residuals
    # re-solve them: close for the corner moves, a rougher guide for the blur
    model.weights = np.ones(len(r))
    J = model.jacobian(p)
    assert J.shape == (len(r), 9) and np.all(np.isfinite(J))
    h = 1e-4
    for k in range(9):
        dp = np.zeros(9)
        dp[k] = h
        fd = (model.residuals(p + dp) - model.residuals(p - dp)) / (2 * h)
        corr = np.corrcoef(fd, J[:, k])[0, 1]
        ratio = np.linalg.norm(J[:, k]) / np.linalg.norm(fd)
        if k < 8:
            assert corr > 0.9 and 0.8 < ratio < 1.25, (k, corr, ratio)
        else:
            assert corr > 0.5 and 0.5 < ratio < 2.0, (k, corr, ratio)


def test_model_decode_reads_a_tag_of_two_pixels_per_bit():
    gray, truth = small_tag(5.0, marker_id=11, seed=3, yaw_deg=10.0)  # about 13 px per side
    dictionary = get_dictionary(DICTIONARY)
    rough = truth + np.random.default_rng(1).normal(0.0, 0.3, (4, 2))
    assert border_contrast(gray, rough, N_CELLS) > 50.0
    found = decode_quad_model(gray, rough, dictionary, N_CELLS)
    assert found is not None and found[0] == 11
    assert np.abs(found[1] - truth).max() < 0.5
    # the same quad read in the other corner order decodes to the same corners
    again = decode_quad_model(gray, np.roll(rough, 1, axis=0), dictionary, N_CELLS)
    assert again[0] == 11 and np.abs(again[1] - found[1]).max() < 1e-6
    # a flat patch has no border, and its cell levels do not read as a marker
    flat = np.full_like(gray, 90)
    assert abs(border_contrast(flat, rough, N_CELLS)) < 1.0
    assert decode_quad_model(flat, rough, dictionary, N_CELLS) is None


def test_read_marker_needs_contrast_a_dark_border_and_a_white_margin():
    dictionary = get_dictionary(DICTIONARY)
    black = marker_black_cells(dictionary, 4, N_CELLS)
    m = N_CELLS + 2
    cells = np.full((m, m), 200.0)
    cells[1:-1, 1:-1] = np.where(black, 20.0, 200.0)
    u = np.r_[cells.ravel(), 0.0]
    quad = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    found = read_marker(u, quad, dictionary, 0.6, 0.35, 16.0)
    assert found is not None and found[0] == 4
    assert read_marker(u, quad, dictionary, 0.6, 0.35, 500.0) is None  # too little contrast
    dark_margin = cells.copy()
    dark_margin[0, :] = dark_margin[-1, :] = dark_margin[:, 0] = 20.0
    assert read_marker(np.r_[dark_margin.ravel(), 0.0], quad, dictionary, 0.6, 0.35, 16.0) is None
    assert read_marker(np.full(m * m + 1, np.nan), quad, dictionary, 0.6, 0.35, 16.0) is None


def test_cell_model_fits_the_levels_of_a_rendered_tag():
    gray, truth = small_tag(5.0, marker_id=11, seed=3, yaw_deg=10.0)
    q = refine_corners_edge(gray, truth, N_CELLS)
    model = CellModel.around(gray, q, N_CELLS, 4)
    mse, u = model.levels(0.8)
    assert u.shape == ((N_CELLS + 2) ** 2 + 1,) and mse < 100.0
    assert CellModel.around(gray, np.zeros((4, 2)), N_CELLS, 4) is None  # a degenerate quad


def test_a_start_from_the_last_fit_lands_on_the_same_corners(tag):
    """The detector's warm start on a moving tracked marker: the last correction and blur as the start."""
    gray, truth = tag
    cells = marker_black_cells(get_dictionary(DICTIONARY), 7, N_CELLS)
    edge = refine_corners_edge(gray, truth + 0.3, N_CELLS)
    cold, info = refine_corners_model(gray.astype(np.float64), edge, cells, return_info=True)
    # the image before's correction differs by a few hundredths of a pixel (the marker moved)
    before = cold - edge + np.random.default_rng(2).normal(0.0, 0.03, (4, 2))
    warm, info_w = refine_corners_model(gray.astype(np.float64), edge, cells, return_info=True,
                                        start_moves=before, sigma0_px=1.1 * info['sigma'])
    assert info['accepted'] and info_w['accepted']
    assert np.abs(warm - cold).max() < 2e-3 and np.abs(cold - truth).max() < 0.1
    assert info_w['sigma'] == pytest.approx(info['sigma'], rel=0.02)
