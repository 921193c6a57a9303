# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The simulator's camera: markers sit where the lens puts them, are detectable and physically imaged."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from dynarray_ros.simulation.camera_renderer import (MarkerPlacement, render_scene, RenderOptions,
                                                     RendererError)
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.image_encoding import decode_image, encode_image, mosaic_bgr
from dynarray_ros.vision.marker_pose import marker_object_points

LENSES = {
    'pinhole': ((), 'plumb_bob'),
    'plumb_bob': ([-0.28, 0.09, 0.0012, -0.0008, -0.012], 'plumb_bob'),
    'rational_polynomial': ([2.1, 0.9, 0.0008, -0.0005, 0.02, 2.45, 1.6, 0.15], 'rational_polynomial'),
    'equidistant': ([0.06, -0.02, 0.004, -0.001], 'equidistant'),
}
_CAMERAS = {}
# a clean linear camera: edges can be located from the pixel values alone
CLEAN = dict(background='uniform', background_level=0.5, gamma=1.0)


def _camera(lens):
    if lens not in _CAMERAS:  # the per-pixel ray cache is built once per camera
        D, model = LENSES[lens]
        _CAMERAS[lens] = CameraModel.from_fov(640, 480, 70.0, D, model)
    return _CAMERAS[lens]


def _pose(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 1.0)):
    """Marker facing the camera (marker z toward it, y up), then rotated by ``rotvec`` (camera axes)."""
    M = np.eye(4)
    M[:3, :3] = cv2.Rodrigues(np.asarray(rotvec, float))[0] @ np.diag([1.0, -1.0, -1.0])
    M[:3, 3] = t
    return M


def _detect(gray, dictionary_name, subpix=False):
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name))
    # OpenCV < 4.7: parameters only from the factory (a default-constructed object crashes detectMarkers)
    params = cv2.aruco.DetectorParameters_create() if hasattr(cv2.aruco, 'DetectorParameters_create') \
        else cv2.aruco.DetectorParameters()
    if subpix:
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    if hasattr(cv2.aruco, 'ArucoDetector'):
        corners, ids, _ = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(gray)
    else:
        corners, ids, _ = cv2.aruco.detectMarkers(gray, dictionary, parameters=params)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}


def _edge_offsets(camera, image, R, t, size, opts, half_len=3.0, fractions=np.linspace(0.3, 0.7, 5)):
    """Measured minus true position (px, along the outward normal) of the black square's edge.

    The edge is located from the area under the normalised profile (exact for any symmetric blur).
    """
    img = image.astype(np.float32)
    black, white = 255.0 * opts.black, 255.0 * opts.white
    corners = marker_object_points(size)
    outward = np.array([[0, 1, 0], [1, 0, 0], [0, -1, 0], [-1, 0, 0]], float)  # sides TL-TR, TR-BR, ...
    s = np.arange(-half_len, half_len + 1e-9, 0.02)
    offsets = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        for f in fractions:
            p = a + f * (b - a)
            pc, qc = R @ p + t, R @ (p + 1e-4 * outward[k]) + t
            u0, u1 = camera.project(np.array([pc, qc]))
            n = (u1 - u0) / np.linalg.norm(u1 - u0)
            xy = (u0 + s[:, None] * n).astype(np.float32)
            prof = cv2.remap(img, xy[:, 0].reshape(1, -1), xy[:, 1].reshape(1, -1), cv2.INTER_LINEAR)[0]
            frac = np.clip((prof - black) / (white - black), 0.0, 1.0)
            offsets.append(half_len - np.trapezoid(frac, s) if hasattr(np, 'trapezoid') else
                           half_len - np.trapz(frac, s))
    return np.array(offsets)


def test_true_corners_are_the_opencv_projection_of_the_square():
    cam = _camera('plumb_bob')
    T = _pose((0.3, -0.5, 0.2), (0.15, -0.1, 1.3))
    r = render_scene(cam, [MarkerPlacement(4, T, 0.12)], 'DICT_4X4_50', RenderOptions(**CLEAN))
    obj = np.array([[-0.06, 0.06, 0], [0.06, 0.06, 0], [0.06, -0.06, 0], [-0.06, -0.06, 0]])
    rvec = cv2.Rodrigues(T[:3, :3])[0]
    ref = cv2.projectPoints(obj, rvec, T[:3, 3], cam.K, cam.D)[0].reshape(4, 2)
    np.testing.assert_allclose(r.true_corners[4], ref, atol=1e-9)
    # OpenCV order: top-left has the smallest x + y in an upright view
    upright = render_scene(cam, [MarkerPlacement(4, _pose(t=(0, 0, 1.0)), 0.12)], 'DICT_4X4_50',
                           RenderOptions(**CLEAN)).true_corners[4]
    assert np.argmin(upright.sum(axis=1)) == 0 and np.argmax(upright.sum(axis=1)) == 2


@pytest.mark.parametrize('lens', sorted(LENSES))
def test_rendered_edges_lie_on_the_projected_square(lens):
    """Sub-pixel edge positions measured in the image agree with the lens projection to < 0.1 px."""
    cam = _camera(lens)
    opts = RenderOptions(**CLEAN)
    rng = np.random.default_rng(11)
    worst = 0.0
    for rotvec, t in [((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # frontal, centred
                      ((0.0, 0.0, 0.3), (0.35, 0.22, 1.0)),  # frontal, near the corner (strong distortion)
                      ((0.5, -0.6, 0.1), (-0.3, 0.1, 1.2))]:  # oblique
        T = _pose(rotvec, t)
        r = render_scene(cam, [MarkerPlacement(3, T, 0.15)], 'DICT_4X4_50', opts, rng)
        worst = max(worst, np.max(np.abs(_edge_offsets(cam, r.gray, T[:3, :3], T[:3, 3], 0.15, opts))))
    assert worst < 0.1


def test_corners_from_fitted_edges_match_the_true_corners():
    cam = _camera('pinhole')  # straight edges: corners are intersections of fitted lines
    opts = RenderOptions(**CLEAN)
    T = _pose((0.2, 0.4, 0.5), (0.05, 0.02, 0.9))
    size = 0.15
    r = render_scene(cam, [MarkerPlacement(9, T, size)], 'DICT_4X4_50', opts)
    R, t = T[:3, :3], T[:3, 3]
    corners = marker_object_points(size)
    fractions = np.linspace(0.15, 0.85, 36)  # many profiles: their interpolation errors average out
    offs = _edge_offsets(cam, r.gray, R, t, size, opts, fractions=fractions).reshape(4, -1)
    lines = []
    outward = np.array([[0, 1, 0], [1, 0, 0], [0, -1, 0], [-1, 0, 0]], float)
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        pts = []
        for j, f in enumerate(fractions):
            p = a + f * (b - a)
            u0, u1 = cam.project(np.array([R @ p + t, R @ (p + 1e-4 * outward[k]) + t]))
            n = (u1 - u0) / np.linalg.norm(u1 - u0)
            pts.append(u0 + offs[k, j] * n)
        pts = np.array(pts)
        centre = pts.mean(axis=0)
        direction = np.linalg.svd(pts - centre)[2][0]
        lines.append((centre, direction))
    measured = []
    for k in range(4):  # corner k is where side k-1 meets side k
        (c0, d0), (c1, d1) = lines[k - 1], lines[k]
        st = np.linalg.solve(np.column_stack([d0, -d1]), c1 - c0)
        measured.append(c0 + st[0] * d0)
    assert np.max(np.abs(np.array(measured) - r.true_corners[9])) < 0.1


@pytest.mark.parametrize('dictionary_name, ids', [('DICT_APRILTAG_36h11', (0, 17, 586)),
                                                  ('DICT_ARUCO_ORIGINAL', (1, 42, 1000)),
                                                  ('DICT_4X4_50', (7, 8, 49))])
def test_markers_are_detected_by_opencv_in_a_realistic_frame(dictionary_name, ids):
    cam = _camera('plumb_bob')
    poses = [_pose((0.2, 0.45, 0.1), (-0.35, -0.05, 1.4)), _pose((-0.3, -0.2, 2.8), (0.1, 0.15, 1.0)),
             _pose((0.1, 0.3, -0.4), (0.4, -0.12, 1.7))]
    markers = [MarkerPlacement(i, T, 0.12) for i, T in zip(ids, poses)]
    opts = RenderOptions(background='clutter', gamma=2.2, light_gradient=0.4, light_angle_deg=30,
                         vignetting=0.2, defocus_sigma_px=0.6, bayer_pattern='rggb', full_well_electrons=8000,
                         read_noise=0.003)
    r = render_scene(cam, markers, dictionary_name, opts, np.random.default_rng(5))
    assert sorted(r.visible_ids) == sorted(ids)
    found = _detect(r.gray, dictionary_name, subpix=True)
    assert set(ids) <= set(found)  # (OpenCV 4.8 also reports an ARUCO_ORIGINAL id in the clutter)
    for i in ids:
        # gamma 2.2 + blur shrink the thresholded square (the paper's segmentation bias): ~1-2 px per corner
        assert np.max(np.abs(found[i] - r.true_corners[i])) < 2.5
        assert np.linalg.norm(found[i].mean(axis=0) - r.true_corners[i].mean(axis=0)) < 1.0


def test_occlusion_follows_depth_order():
    cam = _camera('pinhole')
    opts = RenderOptions(**CLEAN)
    near, far = (0.0, 0.0, 0.9), (0.0, 0.0, 1.5)
    # a small marker in front of the middle of a big one hides the big one's code
    for small_t, big_t, expect_visible in [(near, far, [5]), (far, near, [6])]:
        markers = [MarkerPlacement(5, _pose(t=small_t), 0.08), MarkerPlacement(6, _pose(t=big_t), 0.2)]
        r = render_scene(cam, markers, 'DICT_4X4_50', opts)
        assert r.visible_ids == expect_visible
        assert set(_detect(r.gray, 'DICT_4X4_50')) == set(expect_visible)
        hidden = 6 if expect_visible == [5] else 5
        assert r.visible_fraction[hidden] < 0.9
        assert r.visible_fraction[expect_visible[0]] == 1.0


def test_a_marker_seen_from_behind_shows_the_plate_not_the_code():
    cam = _camera('pinhole')
    opts = RenderOptions(**CLEAN)
    T = _pose((0.0, np.pi, 0.0), (0.0, 0.0, 1.0))  # turned around: printed face away from the camera
    r = render_scene(cam, [MarkerPlacement(2, T, 0.15)], 'DICT_4X4_50', opts)
    assert r.true_corners == {} and r.visible_ids == [] and _detect(r.gray, 'DICT_4X4_50') == {}
    assert abs(float(r.gray[240, 320]) - 255 * opts.back_albedo) <= 1
    edge_on = _pose((0.0, np.pi / 2, 0.0), (0.0, 0.0, 1.0))
    r = render_scene(cam, [MarkerPlacement(2, edge_on, 0.15)], 'DICT_4X4_50', opts)
    assert r.true_corners == {} and r.visible_ids == []


def test_transform_objects_and_4x4_matrices_render_the_same():
    cam = _camera('equidistant')
    T = _pose((0.1, 0.2, 0.3), (0.1, 0.0, 1.2))
    a = render_scene(cam, [MarkerPlacement(1, T, 0.1)], 'DICT_4X4_50', RenderOptions(**CLEAN))
    obj = SimpleNamespace(rotation=T[:3, :3], translation=T[:3, 3])
    b = render_scene(cam, [(1, obj, 0.1)], 'DICT_4X4_50', RenderOptions(**CLEAN))
    np.testing.assert_array_equal(a.image_bgr, b.image_bgr)


def test_bayer_output_is_the_mosaic_of_the_colour_image():
    cam = _camera('plumb_bob')
    markers = [MarkerPlacement(3, _pose(t=(0.1, 0.0, 1.0)), 0.12)]
    colour = render_scene(cam, markers, 'DICT_4X4_50', RenderOptions(gamma=2.2))
    for pattern in ('rggb', 'gbrg'):
        r = render_scene(cam, markers, 'DICT_4X4_50', RenderOptions(gamma=2.2, bayer_pattern=pattern))
        np.testing.assert_array_equal(r.bayer, mosaic_bgr(colour.image_bgr, pattern))
        data, step = encode_image(cv2.cvtColor(r.bayer, cv2.COLOR_GRAY2BGR), 'mono8')
        decoded = decode_image(data, 640, 480, step, 'bayer_%s8' % pattern, demosaic_method='vng')
        np.testing.assert_array_equal(decoded.color_bgr, r.image_bgr)


def test_raw_mosaic_carries_the_sensor_channel_response():
    cam = _camera('pinhole')
    gain = (0.7, 1.0, 0.55)  # B, G, R: a raw sensor without white balance
    opts = RenderOptions(background='uniform', background_level=0.6, bayer_pattern='grbg', channel_gain=gain)
    raw = render_scene(cam, [], 'DICT_4X4_50', opts).bayer.astype(float) / 255.0
    # grbg: G at (0, 0) and (1, 1), R at (0, 1), B at (1, 0)
    assert raw[0::2, 0::2].mean() == pytest.approx(0.6, abs=0.003)
    assert raw[0::2, 1::2].mean() == pytest.approx(0.6 * 0.55, abs=0.003)
    assert raw[1::2, 0::2].mean() == pytest.approx(0.6 * 0.7, abs=0.003)


def test_sensor_noise_has_the_shot_plus_read_variance():
    cam = _camera('pinhole')
    level, fw, read = 0.35, 2000.0, 0.01
    opts = RenderOptions(background='uniform', background_level=level, full_well_electrons=fw,
                         read_noise=read)
    r = render_scene(cam, [], 'DICT_4X4_50', opts, np.random.default_rng(1))
    g = r.image_bgr.astype(float) / 255.0
    expected = np.sqrt(level / fw + read ** 2)
    assert np.std(g) == pytest.approx(expected, rel=0.05)
    assert np.mean(g) == pytest.approx(level, abs=0.002)


def test_gamma_encodes_the_linear_reflectance():
    cam = _camera('pinhole')
    opts = RenderOptions(background='uniform', gamma=2.2, quiet_zone=3.0)
    r = render_scene(cam, [MarkerPlacement(0, _pose(t=(0, 0, 0.5)), 0.15)], 'DICT_4X4_50', opts)
    c = r.true_corners[0]
    quiet = r.gray[int(c[0, 1]) - 12, int(c[:, 0].mean())]  # in the white quiet zone above the square
    assert abs(int(quiet) - round(255 * opts.white ** (1 / 2.2))) <= 1


def _rise_10_90(camera, gray, R, t, side, opts):
    """10-90 % rise distance (px) across the middle of one side of the black square."""
    corners = marker_object_points(0.15)
    outward = np.array([[0, 1, 0], [1, 0, 0], [0, -1, 0], [-1, 0, 0]], float)[side]
    p = 0.5 * (corners[side] + corners[(side + 1) % 4])
    u0, u1 = camera.project(np.array([R @ p + t, R @ (p + 1e-4 * outward) + t]))
    n = (u1 - u0) / np.linalg.norm(u1 - u0)
    s = np.arange(-8.0, 8.0, 0.01)
    xy = (u0 + s[:, None] * n).astype(np.float32)
    prof = cv2.remap(gray.astype(np.float32), xy[:, 0].reshape(1, -1), xy[:, 1].reshape(1, -1),
                     cv2.INTER_LINEAR)[0]
    frac = (prof - 255 * opts.black) / (255 * (opts.white - opts.black))
    return s[np.argmax(frac > 0.9)] - s[np.argmax(frac > 0.1)]


def test_defocus_and_motion_blur_widen_edges_without_moving_them():
    cam = _camera('pinhole')
    T = _pose(t=(0.0, 0.0, 0.6))  # large marker: cells of ~30 px leave room for blurred profiles
    R, t = T[:3, :3], T[:3, 3]
    sigma = 1.5
    opts = RenderOptions(defocus_sigma_px=sigma, **CLEAN)
    r = render_scene(cam, [MarkerPlacement(1, T, 0.15)], 'DICT_4X4_50', opts)
    assert np.max(np.abs(_edge_offsets(cam, r.gray, R, t, 0.15, opts, half_len=7.0))) < 0.1
    # Gaussian edge: 10-90 % over 2.563 sigma (pixel integration adds 1/12 px^2 of variance)
    expected = 2.563 * np.sqrt(sigma ** 2 + 1 / 12)
    assert _rise_10_90(cam, r.gray, R, t, 1, opts) == pytest.approx(expected, rel=0.08)
    # horizontal motion of 8 px: vertical edges (sides 1 and 3) smear over ~0.8 * 8 px, horizontal ones not
    opts = RenderOptions(motion_blur_px=8.0, motion_blur_angle_deg=0.0, **CLEAN)
    r = render_scene(cam, [MarkerPlacement(1, T, 0.15)], 'DICT_4X4_50', opts)
    assert _rise_10_90(cam, r.gray, R, t, 1, opts) == pytest.approx(6.4, abs=0.7)
    assert _rise_10_90(cam, r.gray, R, t, 0, opts) < 1.2
    assert np.max(np.abs(_edge_offsets(cam, r.gray, R, t, 0.15, opts, half_len=7.0))) < 0.1


def test_lighting_gradient_brightens_the_chosen_side():
    cam = _camera('pinhole')
    opts = RenderOptions(background='uniform', background_level=0.4, light_gradient=0.5, light_angle_deg=0.0)
    g = render_scene(cam, [], 'DICT_4X4_50', opts).image_bgr[..., 1].astype(float)
    left, right = g[:, :20].mean(), g[:, -20:].mean()
    half_width = (640 - 20) / 2 / np.hypot(640, 480)  # column-band centres, in diagonals
    assert right / left == pytest.approx((1 + 0.5 * half_width) / (1 - 0.5 * half_width), rel=0.02)
    assert np.ptp(g[:, 320]) <= 1  # no vertical change


def test_bad_scenes_are_refused_with_the_reason():
    cam = _camera('pinhole')
    with pytest.raises(RendererError, match='unknown fiducial dictionary'):
        render_scene(cam, [MarkerPlacement(1, _pose(), 0.1)], 'DICT_5X5_7', RenderOptions(**CLEAN))
    with pytest.raises(RendererError, match='marker id 50 is not in DICT_4X4_50'):
        render_scene(cam, [MarkerPlacement(50, _pose(), 0.1)], 'DICT_4X4_50', RenderOptions(**CLEAN))
    with pytest.raises(RendererError, match='size must be a positive'):
        render_scene(cam, [MarkerPlacement(1, _pose(), 0.0)], 'DICT_4X4_50', RenderOptions(**CLEAN))
    with pytest.raises(RendererError, match='not a proper rotation'):
        render_scene(cam, [MarkerPlacement(1, np.diag([2.0, 1, 1, 1]), 0.1)], 'DICT_4X4_50')
    with pytest.raises(RendererError, match='unique'):
        render_scene(cam, [MarkerPlacement(1, _pose(), 0.1)] * 2, 'DICT_4X4_50')
    with pytest.raises(RendererError, match='bayer_pattern'):
        render_scene(cam, [], 'DICT_4X4_50', RenderOptions(bayer_pattern='rgbg'))
