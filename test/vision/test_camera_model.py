# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Camera intrinsics and distortion: projection against OpenCV, exact undistortion, camera_info formats."""

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dynarray_ros.vision.camera_model import CameraModel, CameraModelError

# coefficients of the order real calibrations give (a 70 degree webcam, a wide lens, a fisheye)
MODELS = {
    'plumb_bob': [-0.28, 0.09, 0.0012, -0.0008, -0.012],
    'rational_polynomial': [2.1, 0.9, 0.0008, -0.0005, 0.02, 2.45, 1.6, 0.15],
    'equidistant': [0.06, -0.02, 0.004, -0.001],
}


def _camera(model, hfov=70.0):
    return CameraModel.from_fov(640, 480, hfov, MODELS[model], model)


def _image_pixels(camera, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    px = np.column_stack([rng.uniform(-0.5, camera.width - 0.5, n),
                          rng.uniform(-0.5, camera.height - 0.5, n)])
    corners = np.array([[0, 0], [camera.width - 1, 0], [0, camera.height - 1],
                        [camera.width - 1, camera.height - 1]], float)
    return np.vstack([px, corners])


@pytest.mark.parametrize('model', sorted(MODELS))
def test_project_matches_opencv(model):
    cam = _camera(model)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.7, 0.7, 200), rng.uniform(1.0, 3.0, 200)])
    K, D = cam.K, np.array(MODELS[model])
    if model == 'equidistant':
        ref = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)[0]
        ref = ref.reshape(-1, 2)
    else:
        ref = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
    assert np.max(np.abs(cam.project(pts) - ref)) < 1e-9
    # our closed-form distortion (used to undistort) is the same model as OpenCV's
    xd = cam.distort_normalized(pts[:, :2] / pts[:, 2:])
    assert np.max(np.abs(xd * [cam.fx, cam.fy] + [cam.cx, cam.cy] - ref)) < 1e-9


@pytest.mark.parametrize('model', sorted(MODELS))
def test_undistort_project_round_trip_over_whole_image(model):
    cam = _camera(model)
    px = _image_pixels(cam)
    xy = cam.undistort_points(px)
    assert np.all(np.isfinite(xy))
    depth = np.random.default_rng(2).uniform(0.3, 5.0, (len(xy), 1))
    back = cam.project(np.column_stack([xy, np.ones(len(xy))]) * depth)
    assert np.max(np.abs(back - px)) < 0.01
    # OpenCV's own cv2.undistortPoints (5 fixed-point iterations) is far less exact at the corners
    if model != 'equidistant':
        cv_xy = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.D).reshape(-1, 2)
        cv_back = cam.project(np.column_stack([cv_xy, np.ones(len(xy))]))
        assert np.max(np.abs(cv_back - px)) > 10 * np.max(np.abs(back - px))


@pytest.mark.parametrize('model', sorted(MODELS))
def test_undistort_pixels_are_the_ideal_pinhole_image(model):
    cam = _camera(model)
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.4, 0.4, 50), rng.uniform(1, 2, 50)])
    ideal = pts[:, :2] / pts[:, 2:] * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    assert np.max(np.abs(cam.undistort_pixels(cam.project(pts)) - ideal)) < 1e-5


def test_points_behind_the_camera_do_not_project():
    cam = _camera('plumb_bob')
    px = cam.project([[0.1, 0.1, -1.0], [0.1, 0.1, 0.0], [0.1, 0.1, 1.0]])
    assert np.all(np.isnan(px[:2])) and np.all(np.isfinite(px[2]))


def test_from_fov_focal_length():
    cam = CameraModel.from_fov(640, 480, 60.0)
    assert cam.fx == pytest.approx(320.0 / math.tan(math.radians(30.0)))
    assert cam.fx == pytest.approx(554.256, abs=1e-3)
    # the image edges subtend the field of view
    left, right = cam.undistort_points([[-0.5, cam.cy], [cam.width - 0.5, cam.cy]])[:, 0]
    assert math.degrees(math.atan(right) - math.atan(left)) == pytest.approx(60.0, abs=1e-9)


@pytest.mark.parametrize('model', sorted(MODELS))
def test_pixel_rays_and_their_jacobian(model):
    cam = _camera(model)
    xy, jac, ok = cam.pixel_rays()
    assert ok.all()
    rows, cols = np.array([0, 100, 239, 479]), np.array([0, 320, 50, 639])
    ref = cam.undistort_points(np.column_stack([cols, rows]).astype(float))
    assert np.max(np.abs(xy[rows, cols] - ref)) * cam.fx < 1e-5
    off = np.array([0.37, -0.29])
    shifted = cam.undistort_points(np.column_stack([cols, rows]) + off)
    linear = xy[rows, cols] + jac[rows, cols] @ off
    assert np.max(np.abs(linear - shifted)) * cam.fx < 2e-3  # second-order term of the lens over 0.5 px


@pytest.mark.parametrize('model', sorted(MODELS))
def test_rectify_moves_a_spot_to_its_pinhole_position(model):
    cam = _camera(model)
    point = np.array([[0.45, -0.3, 1.0]])
    u, v = cam.project(point)[0]
    yy, xx = np.mgrid[0:cam.height, 0:cam.width]
    spot = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 2.0 ** 2))
    rect = cam.rectify((spot * 1000).astype(np.float32))
    ideal = point[0, :2] / point[0, 2] * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    w = rect / rect.sum()
    centroid = np.array([(w * xx).sum(), (w * yy).sum()])
    assert np.linalg.norm(ideal - np.array([u, v])) > 10  # the lens really moves it
    assert np.linalg.norm(centroid - ideal) < 0.25  # spot is magnified a little; centroid stays


@pytest.mark.parametrize('model', sorted(MODELS))
def test_camera_info_yaml_round_trip(model):
    cam = _camera(model)
    cam.frame_id = 'cam_optical'
    text = cam.to_camera_info_yaml('front_camera')
    for key in ('image_width', 'image_height', 'camera_name', 'camera_matrix', 'distortion_model',
                'distortion_coefficients', 'rectification_matrix', 'projection_matrix'):
        assert key + ':' in text
    back = CameraModel.from_camera_info_yaml(text, frame_id='cam_optical')
    assert (back.width, back.height, back.distortion_model) == (640, 480, model)
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.D, cam.D)
    px = _image_pixels(cam, 100)
    np.testing.assert_allclose(back.undistort_points(px), cam.undistort_points(px), atol=1e-12)


def test_reads_a_camera_calibration_yaml_file():
    # as written by ROS camera_calibration / loaded by camera_info_manager
    text = """
image_width: 1280
image_height: 720
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [905.1, 0.0, 641.3, 0.0, 904.2, 362.7, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.11, -0.24, 0.001, -0.002, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [905.1, 0.0, 641.3, 0.0, 0.0, 904.2, 362.7, 0.0, 0.0, 0.0, 1.0, 0.0]
"""
    cam = CameraModel.from_camera_info_yaml(text)
    assert (cam.width, cam.height, cam.fx, cam.cy) == (1280, 720, 905.1, 362.7)
    assert cam.D[1] == -0.24
    with pytest.raises(CameraModelError, match='camera_matrix'):
        CameraModel.from_camera_info_yaml(text.replace('camera_matrix', 'camera_matrx'))
    with pytest.raises(CameraModelError, match='image_width'):
        CameraModel.from_camera_info_yaml(text.replace('image_width', 'width'))


def test_from_camera_info_dict_and_message_like():
    k = [500.0, 0, 320, 0, 500, 240, 0, 0, 1]
    d = [0.01, -0.02, 0.0, 0.0, 0.003]
    cam = CameraModel.from_camera_info({'width': 640, 'height': 480, 'k': k, 'd': d,
                                        'distortion_model': 'plumb_bob', 'frame_id': 'cam'})
    msg = SimpleNamespace(width=640, height=480, k=np.array(k), d=d, distortion_model='plumb_bob',
                          header=SimpleNamespace(frame_id='cam'))
    cam2 = CameraModel.from_camera_info(msg)
    assert cam.frame_id == cam2.frame_id == 'cam'
    np.testing.assert_array_equal(cam.K, cam2.K)
    # a rectified stream: empty D and no model means no distortion
    rect = CameraModel.from_camera_info({'width': 640, 'height': 480, 'k': k, 'd': [],
                                         'distortion_model': ''})
    assert not rect.is_distorted
    info = cam.to_camera_info_dict()
    assert CameraModel.from_camera_info(info).D.tolist() == d


@pytest.mark.parametrize('kwargs, message', [
    (dict(K=np.zeros((3, 3))), 'all zeros'),
    (dict(K=[[-500, 0, 320], [0, 500, 240], [0, 0, 1]]), 'focal lengths must be positive'),
    (dict(K=[[500, 0, 320], [0, 0, 240], [0, 0, 1]]), 'focal lengths must be positive'),
    (dict(K=[[500, 3, 320], [0, 500, 240], [0, 0, 1]]), 'skew'),
    (dict(K=[[500, 0, 320], [0, 500, 240], [0, 0, 2]]), 'form'),
    (dict(K=np.eye(2)), '9 elements'),
    (dict(K=[[np.nan, 0, 320], [0, 500, 240], [0, 0, 1]]), 'NaN'),
    (dict(distortion_model='pinhole_magic'), "unknown distortion_model 'pinhole_magic'"),
    (dict(D=[0.1, 0.2, 0.0]), "'plumb_bob' needs 4 or 5 coefficients, got 3"),
    (dict(D=[0.1] * 5, distortion_model='equidistant'), "'equidistant' needs 4 coefficients, got 5"),
    (dict(D=[0.1] * 5, distortion_model='rational_polynomial'), 'needs 8 coefficients, got 5'),
    (dict(D=[0.1, np.inf, 0, 0, 0]), 'distortion coefficients contain NaN'),
    (dict(width=0), 'image size must be positive'),
    (dict(height=-480), 'image size must be positive'),
])
def test_invalid_parameters_are_refused_with_the_reason(kwargs, message):
    args = dict(width=640, height=480, K=[[500, 0, 320], [0, 500, 240], [0, 0, 1]], D=[0.0] * 5,
                distortion_model='plumb_bob')
    args.update(kwargs)
    with pytest.raises(CameraModelError, match=message.replace('(', r'\(')):
        CameraModel(**args)


def test_opencv_long_distortion_vectors_with_zero_tail_are_accepted():
    d14 = [0.1, -0.05, 0.001, 0.0, 0.01, 0.2, 0.0, 0.01] + [0.0] * 6
    cam = CameraModel(640, 480, [[500, 0, 320], [0, 500, 240], [0, 0, 1]], d14, 'rational_polynomial')
    assert cam.D.size == 8
    with pytest.raises(CameraModelError, match='needs 8 coefficients'):
        CameraModel(640, 480, [[500, 0, 320], [0, 500, 240], [0, 0, 1]], d14[:8] + [0.01] + [0.0] * 5,
                    'rational_polynomial')


def test_a_fold_of_a_strong_radial_model_is_reported_not_guessed():
    # strong barrel distortion: the mapping folds back past r ~ 1.2, so far pixels have no preimage
    cam = CameraModel(640, 480, [[300, 0, 320], [0, 300, 240], [0, 0, 1]], [-0.5, 0.0, 0.0, 0.0, 0.0])
    xy = cam.undistort_points([[320.0, 240.0], [639.0, 479.0]])
    assert np.all(np.isfinite(xy[0])) and np.all(np.isnan(xy[1]))
