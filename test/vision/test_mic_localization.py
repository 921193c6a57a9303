# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The per-image microphone localization pipeline on rendered robot-camera images.

The robot stands at a world pose, its camera sits on the mount of the array file; markers carry the
wireless microphones at their marker-frame offsets.  Truth comes from the scene, estimates from pixels.
"""

import cv2
import numpy as np
import pytest

from dynarray_ros.core.array_config import parse_array_config
from dynarray_ros.core.geometry import Transform
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.fiducial_detection import DetectorSettings
from dynarray_ros.vision.marker_pose import MarkerPoseSettings
from dynarray_ros.vision.mic_localization import MicLocalizer

CHI2_3_3SIGMA = 14.16
ARRAY = {
    'sample_rate': 11025, 'packet_samples': 2048, 'speed_of_sound': 343.0,
    'frames': {'world': 'odom', 'base': 'base_link'},
    'camera': {'frame': 'camera_optical', 'position': [0.10, 0.0, 1.05],
               'orientation': [-0.5, 0.5, -0.5, 0.5]},
    'fiducials': {'dictionary': 'DICT_4X4_50', 'size': 0.12},
    'microphones': [
        {'name': 'robot_left', 'channel': 0, 'mount': 'robot', 'position': [0.0, 0.15, 1.2]},
        {'name': 'robot_right', 'channel': 1, 'mount': 'robot', 'position': [0.0, -0.15, 1.2]},
        {'name': 'wireless_a', 'channel': 2, 'mount': 'fiducial', 'fiducial_id': 7,
         'offset': [0.0, -0.1, 0.0]},
        {'name': 'wireless_b', 'channel': 3, 'mount': 'fiducial', 'fiducial_id': 8,
         'offset': [0.0, -0.1, 0.0], 'size': 0.15},
    ],
    'grid': {'min': [-3.0, -3.0, 0.0], 'max': [3.0, 3.0, 3.0], 'resolution': 0.1},
}
CONFIG = parse_array_config(ARRAY)
CAMERA = CameraModel.from_fov(640, 480, 60.0)
OFFSET = np.array([0.0, -0.1, 0.0])
OPTIONS = RenderOptions(defocus_sigma_px=0.7, read_noise=0.01, light_gradient=0.3)


def robot_pose(x, y, yaw_deg):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return Transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, 0.0]))


def marker_in_world(world_from_base, distance, yaw_deg, x, y):
    """A marker facing the camera at (x, y, distance) in the optical frame, as a world pose."""
    R = np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))[0]
    cam = world_from_base.compose(CONFIG.camera.transform)
    return cam.compose(Transform(R, np.array([x, y, distance])))


def image_of(world_from_base, markers, camera=CAMERA, seed=0):
    """Render ``markers`` [(id, world pose, size)] from the robot at ``world_from_base``."""
    cam_from_world = world_from_base.compose(CONFIG.camera.transform).inverse()
    placements = [MarkerPlacement(i, cam_from_world.compose(T), s) for i, T, s in markers]
    return render_scene(camera, placements, 'DICT_4X4_50', OPTIONS, np.random.default_rng(seed))


def scene(world_from_base):
    a = marker_in_world(world_from_base, 1.4, 25.0, -0.35, 0.05)
    b = marker_in_world(world_from_base, 2.0, -35.0, 0.45, 0.1)
    stray = marker_in_world(world_from_base, 1.8, 0.0, 0.0, -0.3)
    return a, b, [(7, a, 0.12), (8, b, 0.15), (3, stray, 0.12)]


def test_world_positions_and_covariances_from_a_render():
    W = robot_pose(1.0, 0.5, 30.0)
    a, b, markers = scene(W)
    res = image_of(W, markers)
    loc = MicLocalizer(CONFIG, CAMERA)
    out = loc.process_image(res.gray, 100.0, W)
    got = {m.name: m for m in out.located}
    assert set(got) == {'wireless_a', 'wireless_b'}
    for name, T in (('wireless_a', a), ('wireless_b', b)):
        m = got[name]
        err = m.position - T.apply(OFFSET)
        assert np.linalg.norm(err) < 0.01, (name, err)
        assert err @ np.linalg.solve(m.covariance, err) < CHI2_3_3SIGMA
        assert m.status == 'new' and m.stamp == 100.0
    assert got['wireless_a'].channel == 2 and got['wireless_b'].marker_id == 8
    assert out.unknown_ids == [3] and loc.counters['unknown_ids'] == 1
    assert set(out.tracks) == {'wireless_a', 'wireless_b'}
    assert [e.kind for e in out.events] == ['new', 'new']
    # the covariance was rotated into the world: the depth axis of the camera is the long one
    cam_z_world = W.compose(CONFIG.camera.transform).rotation[:, 2]
    w, V = np.linalg.eigh(got['wireless_b'].covariance)
    assert abs(V[:, -1] @ cam_z_world) > 0.8


def test_robot_moves_the_microphones_stay_and_their_tracks_tighten():
    loc = MicLocalizer(CONFIG, CAMERA)
    W0 = robot_pose(0.0, 0.0, 0.0)
    a, b, markers = scene(W0)
    first = loc.process_image(image_of(W0, markers).gray, 1.0, W0)
    sig0 = {m.name: m.sigma for m in first.located}
    # the robot turns and drives: same world markers, new view
    tour = (robot_pose(0.1, 0.05, 4.0), robot_pose(0.2, -0.05, -3.0), robot_pose(0.15, 0.0, 2.0))
    for k, W in enumerate(tour):
        out = loc.process_image(image_of(W, markers, seed=k + 1).gray, 1.5 + 0.5 * k, W)
        assert {m.name: m.status for m in out.located} == {'wireless_a': 'fused', 'wireless_b': 'fused'}
    known = loc.known(3.0)
    for name, T in (('wireless_a', a), ('wireless_b', b)):
        assert np.linalg.norm(known[name].position - T.apply(OFFSET)) < 0.01
        assert known[name].sigma < 0.8 * sig0[name]
    diag = loc.diagnostics()
    assert diag['images'] == 4 and diag['track_fused'] == 6 and diag['unknown_ids'] == 4


def test_duplicate_ids_are_not_used_and_are_counted():
    W = robot_pose(0.0, 0.0, 0.0)
    a, b, _ = scene(W)
    twin = marker_in_world(W, 1.7, 10.0, 0.0, -0.25)
    res = image_of(W, [(7, a, 0.12), (8, b, 0.15)])
    # the renderer draws each id once: paste the twin in from a second render of the same backdrop
    other = image_of(W, [(8, twin, 0.15)], seed=1)
    c = other.true_corners[8]
    x0, y0 = np.floor(c.min(axis=0)).astype(int) - 12
    x1, y1 = np.ceil(c.max(axis=0)).astype(int) + 12
    gray = res.gray.copy()
    gray[y0:y1, x0:x1] = other.gray[y0:y1, x0:x1]
    loc = MicLocalizer(CONFIG, CAMERA)
    assert sorted(d.id for d in loc.detector.detect(gray)) == [7, 8, 8]
    out = loc.process_image(gray, 5.0, W)
    assert [m.name for m in out.located] == ['wireless_a']
    assert out.duplicate_ids == [8] and loc.counters['duplicate_ids'] == 1
    assert any('id 8' in w and 'ambiguous' in w for w in out.warnings)


def test_lost_after_timeout_and_refusals():
    W = robot_pose(0.0, 0.0, 0.0)
    _, _, markers = scene(W)
    loc = MicLocalizer(CONFIG)
    res = image_of(W, markers)
    with pytest.raises(ValueError, match='camera_info'):
        loc.process_image(res.gray, 0.0, W)
    assert loc.counters['no_camera'] == 1
    loc.set_camera(CAMERA)
    loc.process_image(res.image_bgr, 0.0, W)  # colour images are converted
    with pytest.raises(ValueError, match='640x480'):
        loc.process_image(res.gray[:100], 0.5, W)
    empty = image_of(W, [])
    out = loc.process_image(empty.gray, 2.5, W)
    assert sorted((e.kind, e.name) for e in out.events) == [('lost', 'wireless_a'), ('lost', 'wireless_b')]
    assert loc.known(2.5) == {}


def test_distorted_camera():
    cam = CameraModel(640, 480, CAMERA.K, [-0.25, 0.07, 0.0005, -0.0008, -0.008], 'plumb_bob')
    W = robot_pose(-0.5, 1.0, -60.0)
    a, b, markers = scene(W)
    out = MicLocalizer(CONFIG, cam).process_image(image_of(W, markers, camera=cam).gray, 7.0, W)
    got = {m.name: m for m in out.located}
    for name, T in (('wireless_a', a), ('wireless_b', b)):
        assert np.linalg.norm(got[name].position - T.apply(OFFSET)) < 0.01


def test_intrinsics_uncertainty_widens_the_covariance_along_the_ray():
    """The default 0.2 % focal / 0.5 px principal-point sigma adds (z 0.002)^2 in depth; 0 turns it off."""
    W = robot_pose(0.0, 0.0, 0.0)
    _, _, markers = scene(W)
    gray = image_of(W, markers).gray
    exact_pose = MarkerPoseSettings(focal_rel_std=0.0, principal_point_std_px=0.0)
    exact = {m.name: m
             for m in MicLocalizer(CONFIG, CAMERA, pose=exact_pose).process_image(gray, 1.0, W).located}
    wide = {m.name: m for m in MicLocalizer(CONFIG, CAMERA).process_image(gray, 1.0, W).located}
    for name, m in wide.items():
        z = m.position_camera[2]
        added = m.covariance_camera - exact[name].covariance_camera
        fx = CAMERA.K[0, 0]
        assert np.allclose(np.diag(added), [(0.5 * z / fx) ** 2, (0.5 * z / fx) ** 2, (0.002 * z) ** 2],
                           rtol=1e-6)
        assert np.allclose(m.position, exact[name].position)
        # the world covariance is the rotated camera covariance
        Rwc = W.compose(CONFIG.camera.transform).rotation
        assert np.allclose(m.covariance, Rwc @ m.covariance_camera @ Rwc.T, atol=1e-12)
    with pytest.raises(ValueError, match='focal_rel_std'):
        MicLocalizer(CONFIG, CAMERA, pose=MarkerPoseSettings(focal_rel_std=-0.1))
    with pytest.raises(ValueError, match='principal_point_std_px'):
        MicLocalizer(CONFIG, CAMERA, pose=MarkerPoseSettings(principal_point_std_px=(0.5, 0.5, 0.5)))


def test_camera_gamma_and_edge_offset_reach_the_detector_and_fix_gamma_encoded_images():
    W = robot_pose(0.0, 0.0, 0.0)
    a, b, markers = scene(W)
    cam_from_world = W.compose(CONFIG.camera.transform).inverse()
    placements = [MarkerPlacement(i, cam_from_world.compose(T), s) for i, T, s in markers]
    opts = RenderOptions(defocus_sigma_px=0.8, read_noise=0.004, gamma=2.2)
    gray = render_scene(CAMERA, placements, 'DICT_4X4_50', opts, np.random.default_rng(2)).gray
    loc = MicLocalizer(CONFIG, CAMERA, detector=DetectorSettings(camera_gamma=2.2, edge_offset_px=0.0))
    assert loc.detector.settings.camera_gamma == 2.2
    shifted = MicLocalizer(CONFIG, CAMERA, detector=DetectorSettings(edge_offset_px=0.1))
    assert shifted.detector.settings.edge_offset_px == 0.1
    truth = {'wireless_a': a.apply(OFFSET), 'wireless_b': b.apply(OFFSET)}

    def depth_errors(localizer):
        got = {m.name: m for m in localizer.process_image(gray, 1.0, W).located}
        assert set(got) == set(truth)
        return [np.linalg.norm(got[n].position - truth[n]) for n in truth]

    plain, linear = depth_errors(MicLocalizer(CONFIG, CAMERA)), depth_errors(loc)
    # gamma shrinks the tags (too far, by ~1 % of the range); undone, the error drops several-fold
    assert max(linear) < 0.4 * max(plain) and max(linear) < 0.008, (plain, linear)


def test_raw_bayer_mosaic_reaches_the_detector():
    """A gamma-encoded Bayer camera: the raw mosaic is passed on and its corners refined; bad ones refused."""
    from dynarray_ros.vision.image_encoding import decode_image
    W = robot_pose(0.0, 0.0, 0.0)
    a, b, markers = scene(W)
    cam_from_world = W.compose(CONFIG.camera.transform).inverse()
    placements = [MarkerPlacement(i, cam_from_world.compose(T), s) for i, T, s in markers]
    opts = RenderOptions(defocus_sigma_px=0.7, read_noise=0.004, full_well_electrons=8000.0, gamma=2.2,
                         bayer_pattern='grbg', demosaic_method='edge_aware', channel_gain=(0.7, 1.0, 0.55))
    res = render_scene(CAMERA, placements, 'DICT_4X4_50', opts, np.random.default_rng(4))
    decoded = decode_image(np.ascontiguousarray(res.bayer).tobytes(), 640, 480, 640, 'bayer_grbg8')
    assert decoded.bayer_pattern == 'grbg' and np.array_equal(decoded.mosaic, res.bayer)
    truth = {'wireless_a': a.apply(OFFSET), 'wireless_b': b.apply(OFFSET)}
    loc = MicLocalizer(CONFIG, CAMERA, detector=DetectorSettings(camera_gamma=2.2))
    before = loc.detector.n_model_refined
    out = loc.process_image(decoded.gray, 1.0, W, mosaic=decoded.mosaic, bayer_pattern=decoded.bayer_pattern)
    got = {m.name: m for m in out.located}
    assert set(got) == set(truth)
    # every tag (all <= 80 px, the stray id 3 included) fitted on the raw samples
    assert len(out.detections) == 3 and loc.detector.n_model_refined - before == 3
    for name in truth:
        assert np.linalg.norm(got[name].position - truth[name]) < 0.006, name
    with pytest.raises(ValueError, match='bayer_pattern'):
        loc.process_image(decoded.gray, 2.0, W, mosaic=decoded.mosaic, bayer_pattern='xyz')


def _sequence(frames, world_from_base, **detector):
    """Feed rendered frames [(gray)] at 30 fps to one MicLocalizer: (localizer, results)."""
    loc = MicLocalizer(CONFIG, CAMERA, detector=DetectorSettings(**detector))
    return loc, [loc.process_image(g, 10.0 + k / 30.0, world_from_base) for k, g in enumerate(frames)]


def _sightings(results, name):
    return [m for r in results for m in r.located if m.name == name]


def test_static_markers_reuse_their_pattern_fit_without_bias_or_shrunk_covariances():
    """
    A still camera: after the first image, each marker's edge fit plus its last pattern-fit correction.

    The same frames (new noise in each) through the full fit on every image (``static_shift_px`` 0) give
    the reference: the static sightings agree with it in mean, scatter and covariance.
    """
    W = robot_pose(0.0, 0.0, 0.0)
    a, b, markers = scene(W)
    frames = [image_of(W, markers, seed=s).gray for s in range(16)]
    fast_loc, fast = _sequence(frames, W)
    full_loc, full = _sequence(frames, W, static_shift_px=0.0)
    # from the second image on (the tracks exist); id 3 is not in the array file: never tracked
    assert [sorted(d.static for d in r.detections) for r in fast[1:]] == [[False, True, True]] * 15
    assert not any(d.static for r in fast[:1] + full for d in r.detections)
    for name, T in (('wireless_a', a), ('wireless_b', b)):
        s_fast, s_full = _sightings(fast, name), _sightings(full, name)
        assert [m.status for m in s_fast] == ['new'] + ['fused'] * 15
        p_fast = np.array([m.position for m in s_fast[1:]])
        p_full = np.array([m.position for m in s_full[1:]])
        sigma = max(m.sigma for m in s_full)
        # no bias: the mean sightings agree to a small fraction of one sighting's sigma, and with the truth
        assert np.linalg.norm(p_fast.mean(axis=0) - p_full.mean(axis=0)) < 0.1 * sigma
        assert np.linalg.norm(p_fast.mean(axis=0) - T.apply(OFFSET)) < 0.01
        # fresh measurements, not copies: they scatter as the full fit's do
        ratio = np.linalg.norm(p_fast.std(axis=0)) / np.linalg.norm(p_full.std(axis=0))
        assert 0.3 < ratio < 3.0, ratio
        # the same covariance per sighting, and the same fused track
        for mf, mr in zip(s_fast, s_full):
            assert np.trace(mf.covariance) == pytest.approx(np.trace(mr.covariance), rel=0.05)
        assert np.trace(fast_loc.tracker.track(name).covariance) == pytest.approx(
            np.trace(full_loc.tracker.track(name).covariance), rel=0.05)
    assert fast_loc.diagnostics()['static_detections'] == 30
    assert full_loc.diagnostics()['static_detections'] == 0


def test_a_microphone_moved_by_hand_gets_the_full_fit_and_is_followed():
    W = robot_pose(0.0, 0.0, 0.0)
    a, b, markers = scene(W)
    shift = Transform(np.eye(3), W.rotation @ np.array([0.0, 0.03, 0.0]))   # 3 cm to the robot's left
    a2 = shift.compose(a)
    moved = [(7, a2, 0.12)] + markers[1:]
    frames = [image_of(W, markers, seed=s).gray for s in range(6)]
    frames += [image_of(W, moved, seed=s).gray for s in range(6, 12)]
    loc, out = _sequence(frames, W)
    static = [{d.id: d.static for d in r.detections} for r in out]
    assert static[5][7] and static[6][8]   # both still before the move; the other marker stays still
    assert not any(s[7] for s in static[6:9]), 'the moved marker got the full fit'
    s_a = _sightings(out, 'wireless_a')
    assert [m.status for m in s_a[6:9]] == ['outlier', 'outlier', 'moved']
    for m in s_a[6:]:
        err = m.position - a2.apply(OFFSET)
        assert np.linalg.norm(err) < 0.01 and err @ np.linalg.solve(m.covariance, err) < CHI2_3_3SIGMA
    assert static[9][7] and static[11][7]   # static again once the track has moved
    assert np.linalg.norm(loc.tracker.track('wireless_a').position - a2.apply(OFFSET)) < 0.01
