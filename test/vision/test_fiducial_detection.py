# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Fiducial detection on exact renders (every dictionary and refinement) and on real photographs."""

from pathlib import Path
import re

import cv2
import numpy as np
import pytest

from dynarray_ros.core.geometry import Transform
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.corner_refinement import refine_corners_edge
from dynarray_ros.vision.dictionaries import dictionary_names
from dynarray_ros.vision.fiducial_detection import Detection, DetectorSettings, FiducialDetector, REFINEMENTS
from dynarray_ros.vision.marker_quad import side_offsets

PHOTOS = Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'apriltag-photos'
DICTIONARIES = ('DICT_4X4_50', 'DICT_APRILTAG_36h11', 'DICT_ARUCO_ORIGINAL')
CAMERA = CameraModel.from_fov(640, 480, 60.0)


def facing(distance, yaw_deg=0.0, x=0.0, y=0.0, pitch_deg=0.0):
    """Marker facing the camera (its z towards the camera), turned by yaw about its y and pitch about x."""
    R = np.diag([1.0, -1.0, -1.0])
    R = R @ cv2.Rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))[0]
    R = R @ cv2.Rodrigues(np.array([np.radians(pitch_deg), 0.0, 0.0]))[0]
    return Transform(R, np.array([x, y, distance]))


def corner_errors(detection, truth):
    return detection.corners - truth


def radial(err, truth):
    u = truth - truth.mean(axis=0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return (err * u).sum(axis=1)


SCENE = [MarkerPlacement(3, facing(1.2, 25.0, -0.35, -0.1), 0.12),
         MarkerPlacement(5, facing(2.0, -45.0, 0.45, 0.1), 0.12),
         MarkerPlacement(9, facing(1.6, 10.0, 0.05, 0.2, pitch_deg=30.0), 0.10)]
OPTIONS = RenderOptions(defocus_sigma_px=0.7, read_noise=0.008, light_gradient=0.5, light_angle_deg=30.0)


@pytest.fixture(scope='module')
def renders():
    return {d: render_scene(CAMERA, SCENE, d, OPTIONS, np.random.default_rng(1)) for d in DICTIONARIES}


def test_unknown_dictionary_lists_valid_names():
    with pytest.raises(ValueError) as exc:
        FiducialDetector('DICT_5X5_42')
    assert 'DICT_APRILTAG_36h11' in str(exc.value) and 'DICT_4X4_50' in str(exc.value)
    assert 'DICT_ARUCO_ORIGINAL' in dictionary_names()
    FiducialDetector('dict_apriltag_36H11')  # names are case-insensitive


def test_bad_parameters_are_refused_with_their_name():
    with pytest.raises(ValueError, match='corner_refinement'):
        FiducialDetector('DICT_4X4_50', DetectorSettings(corner_refinement='magic'))
    with pytest.raises(ValueError, match='adaptive_thresh_win_size_max'):
        FiducialDetector('DICT_4X4_50', DetectorSettings(adaptive_thresh_win_size_min=23,
                                                         adaptive_thresh_win_size_max=5))
    det = FiducialDetector('DICT_4X4_50')
    with pytest.raises(ValueError, match='single-channel'):
        det.detect(np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(ValueError, match='uint8'):
        det.detect(np.zeros((48, 64), np.float32))


@pytest.mark.parametrize('dictionary', DICTIONARIES)
@pytest.mark.parametrize('refinement', REFINEMENTS)
def test_renders_every_dictionary_and_refinement(renders, dictionary, refinement):
    res = renders[dictionary]
    det = FiducialDetector(dictionary, DetectorSettings(corner_refinement=refinement))
    found = {d.id: d for d in det.detect(res.gray)}
    assert set(found) == {3, 5, 9}, 'wrong ids: %s' % sorted(found)
    errs = np.concatenate([corner_errors(found[i], res.true_corners[i]) for i in found])
    rms = float(np.sqrt((errs ** 2).sum(axis=1).mean()))
    # every method within a pixel; the unbiased edge fit an order of magnitude better
    limit = 0.25 if refinement == 'edge' else 1.0
    assert rms < limit, '%s/%s corner RMS %.3f px' % (dictionary, refinement, rms)
    # one pixel convention for all methods (OpenCV's APRILTAG method natively reports +0.5 px)
    assert np.abs(errs.mean(axis=0)).max() < 0.2, errs.mean(axis=0)
    for d in found.values():
        assert d.perimeter_px == pytest.approx(
            np.linalg.norm(res.true_corners[d.id] - np.roll(res.true_corners[d.id], -1, 0), axis=1).sum(),
            rel=0.01 if refinement == 'edge' else 0.06)


def test_contour_corners_shrink_the_square_and_edge_fit_does_not(renders):
    """The segmentation bias of the paper: OpenCV's contour corners sit inside the true square."""
    res = renders['DICT_4X4_50']
    bias = {}
    for refinement in ('none', 'edge'):
        det = FiducialDetector('DICT_4X4_50', DetectorSettings(corner_refinement=refinement))
        rad = [radial(corner_errors(d, res.true_corners[d.id]), res.true_corners[d.id])
               for d in det.detect(res.gray)]
        bias[refinement] = float(np.mean(np.concatenate(rad)))
    assert bias['none'] < -0.2, bias
    assert abs(bias['edge']) < 0.1, bias


def test_edge_refinement_keeps_bad_starts_and_recovers_from_half_pixel_errors(renders):
    res = renders['DICT_4X4_50']
    truth = res.true_corners[3]
    shrunk = truth.mean(axis=0) + (truth - truth.mean(axis=0)) * 0.97  # ~0.6 px inside
    refined = refine_corners_edge(res.gray, shrunk, 6)
    assert np.abs(refined - truth).max() < 0.2
    blank = np.full_like(res.gray, 128)
    np.testing.assert_array_equal(refine_corners_edge(blank, shrunk, 6), shrunk)


GAMMA_SCENE = [MarkerPlacement(3, facing(1.5, 15.0, -0.3, 0.0), 0.12),
               MarkerPlacement(5, facing(2.5, -20.0, 0.35, 0.05), 0.12)]


def test_camera_gamma_removes_the_gamma_shrink_and_edge_offset_moves_the_sides():
    """A gamma-encoded blurred edge crosses half-way on its dark side; camera_gamma undoes that."""
    opts = RenderOptions(defocus_sigma_px=0.8, read_noise=0.004, gamma=2.2)
    res = render_scene(CAMERA, GAMMA_SCENE, 'DICT_4X4_50', opts, np.random.default_rng(4))

    def bias(params):
        found = {d.id: d for d in FiducialDetector('DICT_4X4_50', params).detect(res.gray)}
        assert set(found) == {3, 5}
        return np.mean([radial(corner_errors(found[i], res.true_corners[i]), res.true_corners[i]).mean()
                        for i in found]), found

    plain, _ = bias(DetectorSettings())
    linear, found = bias(DetectorSettings(camera_gamma=2.2))
    assert plain < -0.1, plain  # the square measured too small (edge fit alone: -0.5 px)
    assert abs(linear) < 0.08, linear
    shifted, moved = bias(DetectorSettings(camera_gamma=2.2, edge_offset_px=0.25))
    assert abs(shifted - linear - 0.25 * np.sqrt(2)) < 0.03  # corners move along the diagonal
    for i in found:  # each side moves 0.25 px outward: the perimeter grows by 8 x 0.25 px
        assert abs(moved[i].perimeter_px - found[i].perimeter_px - 2.0) < 0.05
    with pytest.raises(ValueError, match='camera_gamma'):
        FiducialDetector('DICT_4X4_50', DetectorSettings(camera_gamma=0.0))
    with pytest.raises(ValueError, match='edge_offset_px'):
        FiducialDetector('DICT_4X4_50', DetectorSettings(edge_offset_px=float('nan')))


def test_pattern_fit_beats_the_edge_fit_on_small_tags():
    """19 px tags (3.5 m), Bayer + gamma + blur + noise: the blurred-pattern fit beats the edge fit."""
    rng = np.random.default_rng(8)
    plain = FiducialDetector('DICT_4X4_50', DetectorSettings(camera_gamma=2.2, model_refine_max_side_px=0))
    model = FiducialDetector('DICT_4X4_50', DetectorSettings(camera_gamma=2.2))
    err = {'edge': [], 'model': []}
    for k in range(8):
        pose = facing(3.5 + rng.uniform(-0.1, 0.1), rng.uniform(-10, 10), rng.uniform(-0.3, 0.3),
                      rng.uniform(-0.2, 0.2), rng.uniform(-10, 10))
        opts = RenderOptions(defocus_sigma_px=rng.uniform(0.5, 0.8), read_noise=0.004, gamma=2.2,
                             full_well_electrons=8000.0, bayer_pattern='rggb', demosaic_method='edge_aware',
                             light_gradient=0.4, light_angle_deg=rng.uniform(0, 360), background_seed=k)
        res = render_scene(CAMERA, [MarkerPlacement(7 + k, pose, 0.12)], 'DICT_4X4_50', opts, rng)
        for name, det in (('edge', plain), ('model', model)):
            found = {d.id: d for d in det.detect(res.gray)}
            assert 7 + k in found, (name, k)
            err[name].append(side_offsets(found[7 + k].corners, res.true_corners[7 + k]))
    assert model.n_model_refined == 8 and plain.n_model_refined == 0
    rms = {name: float(np.sqrt(np.mean(np.square(e)))) for name, e in err.items()}
    # measured: edge 0.063 px, model 0.035 px (0.016 without the Bayer mosaic)
    assert rms['model'] < 0.045 and rms['model'] < 0.7 * rms['edge'], rms


@pytest.mark.slow
def test_raw_mosaic_fit_removes_the_size_dependent_demosaic_bias():
    """
    Gamma-encoded Bayer renders, unequal filter gains: refining on the raw mosaic (linearized, levels per
    filter site) instead of the camera's demosaic of encoded values makes the side bias the same for
    19 px and 44 px tags (what one fitted edge offset can absorb) and halves the per-side scatter."""
    rng = np.random.default_rng(3)
    det = FiducialDetector('DICT_4X4_50', DetectorSettings(camera_gamma=2.2))
    offsets = {(mode, dist): [] for mode in ('demosaiced', 'raw') for dist in (1.5, 3.5)}
    for k in range(12):
        dist = (1.5, 3.5)[k % 2]
        pose = facing(dist + rng.uniform(-0.05, 0.05), rng.uniform(-10, 10), rng.uniform(-0.1, 0.1),
                      rng.uniform(-0.1, 0.1), rng.uniform(-10, 10))
        opts = RenderOptions(defocus_sigma_px=rng.uniform(0.5, 0.8), read_noise=0.004, gamma=2.2,
                             full_well_electrons=8000.0, bayer_pattern='rggb', demosaic_method='edge_aware',
                             channel_gain=(0.7, 1.0, 0.55), light_gradient=0.3,
                             light_angle_deg=rng.uniform(0, 360), background='uniform')
        res = render_scene(CAMERA, [MarkerPlacement(7, pose, 0.12)], 'DICT_4X4_50', opts, rng)
        for mode, found in (('demosaiced', det.detect(res.gray)),
                            ('raw', det.detect(res.gray, res.bayer, 'rggb'))):
            (d,) = found
            offsets[mode, dist].append(side_offsets(d.corners, res.true_corners[7]))
    bias = {m: np.mean(offsets[m, 1.5]) - np.mean(offsets[m, 3.5]) for m in ('demosaiced', 'raw')}
    scatter = {m: float(np.std(offsets[m, 3.5])) for m in ('demosaiced', 'raw')}
    # measured: 44 px minus 19 px side bias +0.027 px demosaiced, -0.001 px raw; 19 px side sd 0.027, 0.014 px
    assert abs(bias['raw']) < 0.008 and bias['demosaiced'] > 0.012, bias
    assert scatter['raw'] < 0.7 * scatter['demosaiced'], scatter
    with pytest.raises(ValueError, match='bayer_pattern'):
        det.detect(res.gray, res.bayer, None)
    with pytest.raises(ValueError, match='mosaic'):
        det.detect(res.gray, res.bayer[:-2], 'rggb')


def test_small_tags_are_recovered_by_the_second_pass():
    """
    Tags of 12-16 px side (1.5-2 px per bit) at 4.2-5.4 m: finer bit sampling and the upscaled second
    pass decode nearly all of them, OpenCV's defaults under half."""
    rng = np.random.default_rng(7)
    placements = []
    k = 0
    for row, y in enumerate((-0.9, -0.3, 0.3, 0.9)):
        for x in np.linspace(-1.4, 1.4, 6):
            placements.append(MarkerPlacement(k, facing(4.2 + 0.4 * row, rng.uniform(-30, 30), x, y), 0.12))
            k += 1
    opts = RenderOptions(defocus_sigma_px=0.6, read_noise=0.01, background='uniform')
    res = render_scene(CAMERA, placements, 'DICT_APRILTAG_36h11', opts, rng)
    ids = set(res.visible_ids)
    assert len(ids) == 24

    opencv_like = {d.id for d in _PlainOpenCV('DICT_APRILTAG_36h11').detect(res.gray)}
    tuned = {d.id for d in FiducialDetector('DICT_APRILTAG_36h11').detect(res.gray)}
    assert opencv_like <= ids and tuned <= ids, 'false ids'
    # plain OpenCV: 11 (5.1), 5 (4.8.1, 4.10)
    assert len(opencv_like) <= 14
    assert len(tuned) >= 20 and len(tuned) >= len(opencv_like) + 6, (len(opencv_like), len(tuned))


def test_clutter_without_markers_gives_no_false_ids():
    for seed in range(3):
        opts = RenderOptions(n_clutter_shapes=300, read_noise=0.01, defocus_sigma_px=0.7,
                             background_seed=seed)
        for d in DICTIONARIES:
            res = render_scene(CAMERA, [], d, opts, np.random.default_rng(seed))
            assert FiducialDetector(d).detect(res.gray) == [], (seed, d)


def test_second_pass_only_for_dictionaries_that_rarely_match_random_patterns():
    rates = {d: FiducialDetector(d).random_match_rate for d in
             ('DICT_APRILTAG_36h11', 'DICT_4X4_50', 'DICT_4X4_1000', 'DICT_APRILTAG_16h5')}
    assert rates['DICT_APRILTAG_36h11'] == pytest.approx(4 * 587 * 7807 / 2.0 ** 36)
    assert FiducialDetector('DICT_APRILTAG_36h11').second_pass and FiducialDetector('DICT_4X4_50').second_pass
    assert not FiducialDetector('DICT_4X4_1000').second_pass
    assert not FiducialDetector('DICT_APRILTAG_16h5').second_pass


# ---------------------------------------------------------------------------------- real photographs
def _reference(path):
    tags = []
    for line in path.read_text().splitlines():
        nums = [float(v) for v in re.findall(r'-?\d+(?:\.\d+)?', line)]
        if len(nums) == 9:
            tags.append(np.array(nums[1:]).reshape(4, 2) - 0.5)  # AprilTag C library: +0.5 px vs OpenCV
    return tags


class _PlainOpenCV:
    """OpenCV's detector with its default parameters and dictionary tables, for comparison."""

    def __init__(self, name):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        if hasattr(cv2.aruco, 'ArucoDetector'):
            det = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters())
            self._run = det.detectMarkers
        else:
            params = cv2.aruco.DetectorParameters_create()
            self._run = lambda g: cv2.aruco.detectMarkers(g, d, parameters=params)

    def detect(self, gray):
        corners, ids, _ = self._run(gray)
        ids = [] if ids is None else np.asarray(ids).ravel()
        return [Detection(int(i), np.asarray(c, float).reshape(4, 2), 0.0) for i, c in zip(ids, corners)]


def _score(detector):
    found = total = wrong = 0
    errs = []
    for jpg in sorted(PHOTOS.glob('*.jpg')):
        gray = cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
        refs = _reference(jpg.with_suffix('.txt'))
        dets = detector.detect(gray)
        wrong += sum(d.id != 0 for d in dets)  # every tag in these photos is id 0
        cands = [d.corners for d in dets if d.id == 0]
        total += len(refs)
        for r in refs:
            dist = [np.linalg.norm(c.mean(axis=0) - r.mean(axis=0)) for c in cands]
            if not dist or min(dist) > 5.0:
                continue
            found += 1
            c = cands[int(np.argmin(dist))]
            # corner order differs between the libraries: best cyclic shift, either direction
            best = min((np.roll(cc, s, axis=0) - r for cc in (c, c[::-1]) for s in range(4)),
                       key=lambda e: float((e ** 2).sum()))
            errs.append(best)
    errs = np.concatenate(errs)
    return found, total, wrong, float(np.sqrt((errs ** 2).sum(axis=1).mean()))


@pytest.mark.skipif(not PHOTOS.is_dir(), reason='shared data (real AprilTag photos) not available')
def test_real_photos_recall_and_corner_accuracy():
    base_found, total, base_wrong, base_rms = _score(_PlainOpenCV('DICT_APRILTAG_36h11'))
    found, total2, wrong, rms = _score(FiducialDetector('DICT_APRILTAG_36h11'))
    assert total == total2 == 47
    # plain OpenCV: 36 on 5.x (the data set's README), 20 on 4.8.1, 23 on 4.10
    assert base_found <= 36
    assert found >= 43 and found >= base_found + 7, 'recall %d/47 (OpenCV defaults %d)' % (found, base_found)
    assert wrong == 0 and base_wrong == 0
    # agreement with the AprilTag library's corners: the unbiased edge fit halves the disagreement
    assert rms < 0.75 and rms < 0.7 * base_rms, (rms, base_rms)


def test_in_a_sequence_failed_second_pass_candidates_wait_and_small_tags_are_still_found():
    """Rejected candidates the second pass failed on are retried every ``rescue_retry_frames`` images."""
    opts = RenderOptions(n_clutter_shapes=300, read_noise=0.01, defocus_sigma_px=0.7, background_seed=0)
    clutter = render_scene(CAMERA, [], 'DICT_APRILTAG_36h11', opts, np.random.default_rng(0)).gray
    det = FiducialDetector('DICT_APRILTAG_36h11', DetectorSettings(rescue_retry_frames=3))
    skipped = []
    for _ in range(5):
        assert det.detect(clutter, tracked_ids=set()) == []
        skipped.append(det.n_rescue_skipped)
    k = skipped[1]
    assert skipped[0] == 0 and k > 0
    # images 2 and 3 skip them, image 4 (3 after the failure) tries them all again, image 5 skips again
    assert skipped[2:] == [2 * k, 2 * k, 3 * k]
    # small tags the second pass decodes are decoded in every image of a sequence
    rng = np.random.default_rng(7)
    placements = [MarkerPlacement(6 * row + j, facing(4.2 + 0.4 * row, rng.uniform(-30, 30), x, y), 0.12)
                  for row, y in enumerate((-0.9, -0.3, 0.3, 0.9))
                  for j, x in enumerate(np.linspace(-1.4, 1.4, 6))]
    res = render_scene(CAMERA, placements, 'DICT_APRILTAG_36h11',
                       RenderOptions(defocus_sigma_px=0.6, read_noise=0.01, background='uniform'), rng)
    alone = FiducialDetector('DICT_APRILTAG_36h11')
    ids = {d.id for d in alone.detect(res.gray)}
    second = alone.n_upscaled + alone.n_model_decoded
    assert second > 0
    seq = FiducialDetector('DICT_APRILTAG_36h11')
    assert all({d.id for d in seq.detect(res.gray, tracked_ids=set())} == ids for _ in range(4))
    assert seq.n_upscaled + seq.n_model_decoded == 4 * second
