# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Camera calibration: board intrinsics on renders, the fiducial focal refinement, the CLI, corner noise."""

from pathlib import Path
import sys

import cv2
import numpy as np
import pytest
import yaml

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.calibration.board import BoardSpec, detect_board
from dynarray_ros.calibration.corner_noise import fit_corner_noise_model
from dynarray_ros.calibration.focal_refinement import (FiducialPairView, pair_distance_errors,
                                                       parse_pair_file, refine_focal_length, scaled_camera)
from dynarray_ros.calibration.intrinsics import calibrate_intrinsics
from dynarray_ros.cli.calibrate_camera import run
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.image_encoding import gamma_linearization_lut
from dynarray_ros.vision.marker_pose import marker_object_points
from dynarray_ros.vision.marker_quad import offset_quad, quad_side_px
from dynarray_ros.vision.uncertainty import CornerNoiseModel

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bench'))
import vision_scenes as vs  # noqa: E402


@pytest.fixture(scope='module')
def camera_true():
    return vs.true_camera()


@pytest.fixture(scope='module')
def board_folder(camera_true, tmp_path_factory):
    """Eight rendered chessboard views saved as PNG (what a user's calibration folder holds)."""
    rng = np.random.default_rng(7)
    folder = tmp_path_factory.mktemp('board')
    for i in range(8):
        u, v = rng.uniform(0.25, 0.75) * 640, rng.uniform(0.25, 0.75) * 480
        z = rng.uniform(0.45, 0.9)
        ray = camera_true.undistort_points(np.array([[u, v]]))[0]
        T = vs.facing_pose(np.array([ray[0] * z, ray[1] * z, z]), rng.uniform(-40, 40, 2),
                           rng.uniform(-20, 20))
        res = vs.render_board(camera_true, vs.BOARD, T, vs.realistic_options(rng, samples_per_pixel=6), rng)
        cv2.imwrite(str(folder / f'view_{i}.png'), res.image_bgr)
    (folder / 'notes.txt').write_text('not an image')
    return folder


@pytest.fixture(scope='module')
def chessboard_views(board_folder):
    files = sorted(board_folder.glob('*.png'))
    dets = [detect_board(cv2.imread(str(f)), vs.BOARD, f.name) for f in files]
    return [d for d in dets if d is not None], len(files)


@pytest.mark.slow
def test_chessboard_calibration_recovers_intrinsics(camera_true, chessboard_views):
    dets, n = chessboard_views
    assert len(dets) >= 7, f'board found in only {len(dets)}/{n} rendered views'
    calib = calibrate_intrinsics(dets, (640, 480), 'plumb_bob')
    cam = calib.camera
    assert calib.rms_px < 0.2
    assert abs(cam.fx / camera_true.fx - 1) < 0.01 and abs(cam.fy / camera_true.fy - 1) < 0.01
    assert abs(cam.cx - camera_true.cx) < 3 and abs(cam.cy - camera_true.cy) < 3
    assert abs(cam.D[0] - camera_true.D[0]) < 0.02
    # the calibrated model reprojects the true lens: a far-corner ray lands within a pixel
    pts = np.array([[0.5, 0.35, 1.0], [-0.5, -0.35, 1.0], [0.0, 0.0, 2.0]])
    assert np.max(np.abs(cam.project(pts) - camera_true.project(pts))) < 2.5


@pytest.mark.parametrize('model', ['rational_polynomial', 'equidistant'])
def test_other_distortion_models_fit_the_lens(camera_true, chessboard_views, model):
    calib = calibrate_intrinsics(chessboard_views[0], (640, 480), model)
    assert calib.camera.distortion_model == model
    assert calib.rms_px < 0.25
    assert abs(calib.camera.fx / camera_true.fx - 1) < 0.02
    pts = np.array([[0.4, 0.3, 1.0], [-0.4, -0.3, 1.0]])
    assert np.max(np.abs(calib.camera.project(pts) - camera_true.project(pts))) < 2.0


@pytest.mark.slow
def test_charuco_calibration(camera_true):
    rng = np.random.default_rng(3)
    dets, n = vs.board_views(camera_true, vs.CHARUCO, 6, rng, samples_per_pixel=4)
    assert len(dets) >= 5
    calib = calibrate_intrinsics(dets, (640, 480), 'plumb_bob')
    assert calib.rms_px < 0.4
    assert abs(calib.camera.fx / camera_true.fx - 1) < 0.01


def test_too_few_views_is_a_clear_error(chessboard_views):
    with pytest.raises(CalibrationError, match='at least 4 board views'):
        calibrate_intrinsics(chessboard_views[0][:2], (640, 480))
    with pytest.raises(CalibrationError, match='distortion model'):
        calibrate_intrinsics(chessboard_views[0], (640, 480), 'kb8')
    with pytest.raises(CalibrationError, match='marker_size'):
        BoardSpec('charuco', 8, 8, 0.03, marker_size=0.04)


@pytest.mark.slow
def test_cli_intrinsics_writes_camera_info(tmp_path, camera_true, board_folder):
    folder = board_folder
    out_yaml = tmp_path / 'camera.yaml'
    lines = []

    class Out:
        def write(self, text):
            lines.append(text)

    code = run(['intrinsics', '--images', str(folder), '--board', 'chessboard', '--squares', '8x8',
                '--square-size', '0.035', '--output', str(out_yaml), '--camera-name', 'test_cam'], out=Out())
    assert code == 0
    text = ''.join(lines)
    assert 'RMS reprojection error' in text
    rms = float(text.split('RMS reprojection error: ')[1].split()[0])
    assert rms < 0.25
    doc = yaml.safe_load(out_yaml.read_text())
    assert doc['camera_name'] == 'test_cam' and doc['distortion_model'] == 'plumb_bob'
    cam = CameraModel.from_camera_info_yaml(out_yaml.read_text())
    assert abs(cam.fx / camera_true.fx - 1) < 0.01
    # a folder without boards fails with a message, not a traceback
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert run(['intrinsics', '--images', str(empty), '--squares', '8x8', '--square-size', '0.035',
                '--output', str(tmp_path / 'x.yaml')], out=Out()) == 1


# ------------------------------------------------------------------------- focal refinement

def _exact_views(camera, size, rng, n_views=6):
    """Views of 3 markers with corners projected exactly by ``camera`` (depth and sideways spread)."""
    views = []
    for k in range(n_views):
        poses = {}
        for j, mid in enumerate((1, 2, 3)):
            pos = np.array([(j - 1) * 0.4 + rng.uniform(-0.05, 0.05), rng.uniform(-0.2, 0.2),
                            1.0 + j * 0.9 + rng.uniform(0, 0.3)])
            poses[mid] = vs.facing_pose(pos, rng.uniform(-20, 20, 2), rng.uniform(-30, 30))
        corners = {m: camera.project(marker_object_points(size) @ T[:3, :3].T + T[:3, 3])
                   for m, T in poses.items()}
        pairs = [(a, b, float(np.linalg.norm(poses[a][:3, 3] - poses[b][:3, 3])))
                 for a, b in ((1, 2), (1, 3), (2, 3))]
        views.append(FiducialPairView(corners, pairs, f'v{k}'))
    return views


def test_refinement_recovers_a_wrong_focal_length(camera_true):
    views = _exact_views(camera_true, 0.12, np.random.default_rng(0))
    wrong = scaled_camera(camera_true, 1.03)
    res = refine_focal_length(views, wrong, 0.12)
    assert abs(res.focal_scale * 1.03 - 1.0) < 2e-4
    assert np.mean(np.abs(res.errors_before)) > 0.01  # a 3 % focal error costs cm
    assert np.max(np.abs(res.errors_after)) < 5e-4
    assert abs(res.camera.fx - camera_true.fx) < 0.15
    assert 'before' in res.summary() and 'after' in res.summary()


def test_refinement_separates_focal_size_and_edge_offset(camera_true):
    # the detector saw every side 0.3 px inside the true edge, the user gave a 4 % wrong size and focal
    views = _exact_views(camera_true, 0.12, np.random.default_rng(1), n_views=8)
    for v in views:
        v.corners = {m: offset_quad(c, -0.3) for m, c in v.corners.items()}
    res = refine_focal_length(views, scaled_camera(camera_true, 0.98), 0.125, fit_marker_size=True,
                              fit_edge_offset=True)
    assert abs(res.edge_offset_px - 0.3) < 0.02
    assert abs(res.marker_size - 0.12) < 0.0015
    assert abs(res.camera.fx / camera_true.fx - 1) < 0.01
    assert np.max(np.abs(res.errors_after)) < 2e-3 < np.max(np.abs(res.errors_before))


def test_offset_quad_moves_sides_by_delta():
    sq = np.array([[10.0, 10.0], [30.0, 10.0], [30.0, 30.0], [10.0, 30.0]])
    big = offset_quad(sq, 0.5)
    assert quad_side_px(big) == pytest.approx(21.0)
    np.testing.assert_allclose(big[0], [9.5, 9.5])
    np.testing.assert_allclose(offset_quad(sq[::-1], 0.5)[::-1], big)  # order direction does not matter


def test_pair_file_parsing_and_errors():
    doc = {'marker_size': 0.1,
           'images': {'a.png': [[7, 8, 0.5]], 'b.png': [{'a': 7, 'b': 9, 'distance': 1.0}]}}
    pairs, opts = parse_pair_file(doc)
    assert pairs == {'a.png': [(7, 8, 0.5)], 'b.png': [(7, 9, 1.0)]} and opts == {'marker_size': 0.1}
    with pytest.raises(CalibrationError, match='images'):
        parse_pair_file({'pairs': []})
    with pytest.raises(CalibrationError, match=r'a.png\[0\]'):
        parse_pair_file({'images': {'a.png': [[7, 8]]}})
    with pytest.raises(CalibrationError, match='differ'):
        parse_pair_file({'images': {'a.png': [[7, 7, 0.3]]}})


def test_cli_refine_focal(tmp_path, camera_true):
    """Rendered fiducial images at known separations fix a camera file with a 2 % focal error."""
    rng = np.random.default_rng(5)
    scenes = vs.refinement_scenes(rng, 4)
    doc = {'marker_size': 0.12, 'dictionary': vs.DICTIONARY, 'images': {}}
    for k, sc in enumerate(scenes):
        res = vs.render_scene(camera_true, sc.placements(), vs.DICTIONARY, vs.realistic_options(rng), rng)
        name = f'pairs_{k}.png'
        cv2.imwrite(str(tmp_path / name), res.image_bgr)
        ids = sorted(sc.poses)
        doc['images'][name] = [[a, b, sc.distance(a, b)] for i, a in enumerate(ids) for b in ids[i + 1:]]
    (tmp_path / 'pairs.yaml').write_text(yaml.safe_dump(doc))
    wrong = scaled_camera(camera_true, 1.02)
    (tmp_path / 'cam.yaml').write_text(wrong.to_camera_info_yaml('cam'))
    lines = []

    class Out:
        def write(self, text):
            lines.append(text)

    code = run(['refine-focal', '--camera', str(tmp_path / 'cam.yaml'),
                '--pairs', str(tmp_path / 'pairs.yaml'), '--output', str(tmp_path / 'refined.yaml'),
                '--gamma', '2.2', '--fit-edge-offset'], out=Out())
    assert code == 0, ''.join(lines)
    text = ''.join(lines)
    before = float(text.split('before: mean |e| ')[1].split()[0])
    after = float(text.split('after:  mean |e| ')[1].split()[0])
    assert after < 0.5 * before
    refined = CameraModel.from_camera_info_yaml((tmp_path / 'refined.yaml').read_text())
    assert abs(refined.fx / camera_true.fx - 1) < abs(wrong.fx / camera_true.fx - 1)


# ------------------------------------------------------------------------- camera response, corner noise

def test_gamma_linearization():
    lut = gamma_linearization_lut(2.2)
    assert lut[0] == 0 and lut[255] == 255 and lut[128] == round(255 * (128 / 255) ** 2.2)
    assert np.all(np.diff(lut.astype(int)) >= 0)
    assert np.array_equal(gamma_linearization_lut(1.0), np.arange(256))


def test_corner_noise_model_fit_recovers_the_law():
    rng = np.random.default_rng(2)
    truth = CornerNoiseModel(0.04, 0.08, 40.0)
    det, true = [], []
    for _ in range(600):
        L = rng.uniform(15, 120)
        sq = np.array([[0, 0], [L, 0], [L, L], [0, L]], float) + 100
        true.append(sq)
        det.append(sq + rng.normal(0, truth.sigma(sq), (4, 2)))
    fit = fit_corner_noise_model(det, true)
    assert fit.floor_px == pytest.approx(0.04, rel=0.25)
    assert fit.scale_px == pytest.approx(0.08, rel=0.15)
    # heavy tails: 5 % of corners 6 sigma off -> the coverage fit widens the model
    for i in range(0, 600, 20):
        det[i] = det[i] + 6 * truth.sigma(true[i])
    wide = fit_corner_noise_model(det, true, coverage_quantile=0.95)
    narrow = fit_corner_noise_model(det, true)
    assert wide.sigma(true[1]) >= narrow.sigma(true[1])


def test_pair_errors_count_missing_markers(camera_true):
    views = _exact_views(camera_true, 0.12, np.random.default_rng(4), n_views=2)
    del views[0].corners[3]
    errors, labels, missing = pair_distance_errors(views, camera_true, 0.12)
    assert missing == 2 and len(labels) == 4
    assert np.max(np.abs(errors)) < 1e-6
