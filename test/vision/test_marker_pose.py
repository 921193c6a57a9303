# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Square-marker pose: accuracy on renders, ambiguity resolution and calibrated covariances.

Coverage is tested with the 3-sigma region of a 3D Gaussian: the squared Mahalanobis distance of the true
error below the chi-square(3) quantile of 99.73 % (14.16).
"""

import cv2
import numpy as np
import pytest

from dynarray_ros.core.geometry import Transform
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.fiducial_detection import FiducialDetector
from dynarray_ros.vision.marker_pose import (estimate_marker_pose, marker_object_points, point_covariance,
                                             point_in_camera)

CHI2_3_3SIGMA = 14.16
CAMERA = CameraModel.from_fov(640, 480, 60.0)
SIZE = 0.12
OFFSET = np.array([0.0, -0.1, 0.0])  # microphone below the marker (array file example)


def facing(distance, yaw_deg=0.0, x=0.0, y=0.0, pitch_deg=0.0):
    R = np.diag([1.0, -1.0, -1.0])
    R = R @ cv2.Rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))[0]
    R = R @ cv2.Rodrigues(np.array([np.radians(pitch_deg), 0.0, 0.0]))[0]
    return Transform(R, np.array([x, y, distance]))


def rotation_error(Ra, Rb):
    return float(np.linalg.norm(cv2.Rodrigues(Ra @ Rb.T)[0]))


def mahalanobis2(err, cov):
    return float(err @ np.linalg.solve(cov, err))


def project(camera, T, size=SIZE):
    return camera.project(T.apply(marker_object_points(size)))


def test_exact_corners_give_the_exact_pose_with_every_distortion_model():
    models = [CAMERA,
              CameraModel(640, 480, CAMERA.K, [-0.28, 0.09, 0.001, -0.0005, -0.01], 'plumb_bob'),
              CameraModel(640, 480, CAMERA.K, [0.3, -0.1, 0.0, 0.0, 0.0, 0.6, -0.2, 0.05],
                          'rational_polynomial'),
              CameraModel(640, 480, CAMERA.K, [0.05, -0.02, 0.01, -0.003], 'equidistant')]
    T = facing(1.3, 35.0, 0.45, -0.25, pitch_deg=-20.0)
    for cam in models:
        pose = estimate_marker_pose(project(cam, T), SIZE, cam)
        assert np.abs(pose.translation - T.translation).max() < 1e-7, cam
        assert rotation_error(pose.rotation, T.rotation) < 1e-7
        assert pose.reprojection_error < 1e-5
    # the same through a (K, D, model) tuple
    cam = models[3]
    pose = estimate_marker_pose(project(cam, T), SIZE, (cam.K, cam.D, 'equidistant'))
    assert np.abs(pose.translation - T.translation).max() < 1e-7


def test_bad_input_is_refused_with_a_reason():
    uv = project(CAMERA, facing(1.0))
    with pytest.raises(ValueError, match='corners'):
        estimate_marker_pose(uv[:3], SIZE, CAMERA)
    with pytest.raises(ValueError, match='size'):
        estimate_marker_pose(uv, -0.1, CAMERA)
    with pytest.raises(ValueError, match='corner_sigma_px'):
        estimate_marker_pose(uv, SIZE, CAMERA, corner_sigma_px=0.0)
    with pytest.raises(TypeError, match='camera'):
        estimate_marker_pose(uv, SIZE, 'camera')


def test_pose_on_a_render_at_1_5_m_is_within_1_cm():
    T = facing(1.5, 30.0, 0.2, -0.1)
    opts = RenderOptions(defocus_sigma_px=0.8, read_noise=0.01, light_gradient=0.4)
    res = render_scene(CAMERA, [MarkerPlacement(7, T, SIZE)], 'DICT_4X4_50', opts, np.random.default_rng(2))
    (det,) = FiducialDetector('DICT_4X4_50').detect(res.gray)
    pose = estimate_marker_pose(det.corners, SIZE, CAMERA)
    err = pose.translation - T.translation
    assert np.linalg.norm(err) < 0.01, err
    assert rotation_error(pose.rotation, T.rotation) < np.radians(3.0)
    mic_err = point_in_camera(pose, OFFSET) - T.apply(OFFSET)
    assert np.linalg.norm(mic_err) < 0.01, mic_err


def test_oblique_marker_picks_the_right_ippe_solution():
    T = facing(1.0, 50.0, 0.1, 0.05, pitch_deg=15.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        uv = project(CAMERA, T) + rng.normal(0.0, 0.3, (4, 2))
        pose = estimate_marker_pose(uv, SIZE, CAMERA)
        assert pose.alternative is not None
        assert rotation_error(pose.rotation, T.rotation) < np.radians(3.0)
        # the flipped solution is far away in rotation and explains the corners much worse
        assert rotation_error(pose.alternative.rotation, T.rotation) > np.radians(30.0)
        assert pose.ambiguity_ratio < 0.3
        assert pose.alternative_weight < 1e-3  # resolved: the covariance is not widened


def test_previous_pose_resolves_an_ambiguous_far_frontal_marker():
    """
    Far and nearly frontal, the two IPPE solutions fit noisy corners about equally well: the lower
    error picks the wrong one often, the previous pose almost never, and the covariance admits the doubt."""
    T = facing(3.5, 12.0, 0.3, 0.0)
    rng = np.random.default_rng(4)
    wrong_alone = wrong_prev = ambiguous = 0
    n = 60
    for _ in range(n):
        uv = project(CAMERA, T) + rng.normal(0.0, 0.3, (4, 2))
        alone = estimate_marker_pose(uv, SIZE, CAMERA)
        prev = estimate_marker_pose(uv, SIZE, CAMERA, previous=T.rotation)
        if alone.alternative is None:
            continue
        ambiguous += alone.alternative_weight > 0.05

        def wrong(p):
            return rotation_error(p.rotation, T.rotation) > rotation_error(p.alternative.rotation, T.rotation)
        wrong_alone += wrong(alone)
        wrong_prev += wrong(prev)
        if wrong(alone):
            # when the data chose wrongly they had not excluded the right solution
            assert alone.alternative_weight > 0.05
    assert ambiguous > n // 2
    assert wrong_alone > 0.2 * n
    assert wrong_prev <= 0.05 * n, (wrong_alone, wrong_prev)


def _coverage_trial(rng, distance, angle):
    T = facing(distance, angle * rng.choice([-1, 1]), rng.uniform(-0.2, 0.2) * distance,
               rng.uniform(-0.15, 0.15) * distance, pitch_deg=rng.uniform(-15, 15))
    uv = project(CAMERA, T) + rng.normal(0.0, 0.3, (4, 2))
    pose = estimate_marker_pose(uv, SIZE, CAMERA, corner_sigma_px=0.3)
    e_mic = point_in_camera(pose, OFFSET) - T.apply(OFFSET)
    e_centre = pose.translation - T.translation
    return (mahalanobis2(e_mic, point_covariance(pose, OFFSET)),
            mahalanobis2(e_centre, pose.covariance[3:, 3:]))


@pytest.mark.slow
def test_monte_carlo_3_sigma_covers_the_true_error():
    """
    Synthetic corner noise of the assumed size: the predicted 3-sigma region holds the true error in
    >= 95 % of trials at every distance / angle, and is not grossly inflated (median chi2 near 2.37)."""
    rng = np.random.default_rng(5)
    for distance in (0.5, 1.5, 2.5, 4.0):
        for angle in (0.0, 35.0, 70.0):
            m2 = np.array([_coverage_trial(rng, distance, angle) for _ in range(80)])
            covered = (m2 < CHI2_3_3SIGMA).mean(axis=0)
            assert covered.min() >= 0.95, (distance, angle, covered)
            # the median of a chi2(3) is 2.37: well below means an over-wide (useless) covariance
            assert np.median(m2[:, 1]) > 0.4, (distance, angle, np.median(m2, axis=0))


@pytest.mark.slow
def test_render_sweep_3_sigma_covers_the_true_error():
    """Rendered images (blur, noise, light gradient), detector corners, 0.5-4 m and 0-70 deg."""
    opts = RenderOptions(defocus_sigma_px=0.7, read_noise=0.01, light_gradient=0.3)
    rng = np.random.default_rng(6)
    det = FiducialDetector('DICT_4X4_50')
    m2, errs = [], {}
    for distance in (0.5, 1.0, 2.0, 3.0, 4.0):
        for angle in (0.0, 30.0, 50.0, 70.0):
            markers = []
            for k, x in enumerate((-0.22, 0.0, 0.22)):
                T = facing(distance, angle * (-1) ** k, x * distance, rng.uniform(-0.1, 0.1) * distance,
                           pitch_deg=rng.uniform(-10, 10))
                markers.append(MarkerPlacement(k + 1, T, SIZE))
            res = render_scene(CAMERA, markers, 'DICT_4X4_50', opts, rng)
            found = {d.id: d for d in det.detect(res.gray)}
            for m in markers:
                if m.id not in found:
                    continue
                pose = estimate_marker_pose(found[m.id].corners, SIZE, CAMERA, corner_sigma_px=0.3)
                e = point_in_camera(pose, OFFSET) - m.T_cam_marker.apply(OFFSET)
                m2.append(mahalanobis2(e, point_covariance(pose, OFFSET)))
                err = np.linalg.norm(pose.translation - m.T_cam_marker.translation)
                errs.setdefault(distance, []).append(err)
    m2 = np.array(m2)
    assert len(m2) >= 50
    assert (m2 < CHI2_3_3SIGMA).mean() >= 0.95, np.sort(m2)[-10:]
    medians = {k: np.median(v) for k, v in errs.items()}
    assert medians[1.0] < 0.005 and medians[2.0] < 0.015, medians


def test_a_static_markers_previous_pose_starts_the_refinement_at_the_same_minimum():
    """The localizer's static path: the pose of the image before starts the refinement of new corners."""
    placement = MarkerPlacement(4, facing(2.0, 35.0, 0.2, -0.1), SIZE)
    res = render_scene(CAMERA, [placement], 'DICT_4X4_50', RenderOptions(read_noise=0.0),
                       np.random.default_rng(3))
    (det,) = FiducialDetector('DICT_4X4_50').detect(res.gray)
    before = estimate_marker_pose(det.corners, SIZE, CAMERA)
    # the next image's corners, a few hundredths of a pixel away (the static threshold is 0.15 px)
    moved = det.corners + np.random.default_rng(4).normal(0.0, 0.03, (4, 2))
    cold = estimate_marker_pose(moved, SIZE, CAMERA)
    warm = estimate_marker_pose(moved, SIZE, CAMERA, start=before)
    assert np.linalg.norm(warm.translation - cold.translation) < 1e-7
    assert rotation_error(warm.rotation, cold.rotation) < 1e-6
    assert np.allclose(warm.covariance, cold.covariance, rtol=1e-3, atol=1e-12)
    assert warm.alternative_weight == pytest.approx(cold.alternative_weight, abs=1e-3)
    assert np.linalg.norm(warm.translation - before.translation) > 1e-5   # the new corners were used
