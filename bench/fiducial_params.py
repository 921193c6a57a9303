# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Measure detector settings: recall, corner error and time on real photos and on exact renders.

Times are median CPU (process) milliseconds per image of ``detect`` in this process, so a loaded machine
inflates them less than wall time; compare variants within one run.

Usage::

    python bench/fiducial_params.py            # all variants
    python bench/fiducial_params.py --quick    # defaults vs OpenCV-like only

Real photos: ../shared/data/apriltag-photos (AprilTag 36h11, reference corners from the AprilTag C library,
which is not ground truth: on exact renders its corners are off by about 0.16 px RMS).  Renders: a 640x480,
60 deg camera, three scenes of 24 DICT_APRILTAG_36h11 / DICT_4X4_50 markers at 1-5.4 m, defocus 0.6-0.8 px,
read noise and a light gradient; truth corners from the renderer.
"""

import argparse
from pathlib import Path
import re
import sys
import time

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from dynarray_ros.core.geometry import Transform  # noqa: E402
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions  # noqa: E402
from dynarray_ros.vision.camera_model import CameraModel  # noqa: E402
from dynarray_ros.vision.fiducial_detection import Detection, DetectorSettings, FiducialDetector  # noqa: E402

PHOTOS = Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'apriltag-photos'

VARIANTS = [
    ('defaults', {}),
    ('plain OpenCV', None),
    ('OpenCV defaults', dict(model_decode=False, upscale_small=False, perspective_remove_pixel_per_cell=4,
                             corner_refinement='none')),
    ('no model decode', dict(model_decode=False)),
    ('no upscale', dict(upscale_small=False)),
    ('model fit up to 48 px', dict(model_decode_max_side_px=48.0)),
    ('no second pass', dict(model_decode=False, upscale_small=False)),
    ('upscale x2', dict(upscale_factor=2)),
    ('upscale x4', dict(upscale_factor=4)),
    ('pixel/cell 4', dict(perspective_remove_pixel_per_cell=4)),
    ('thresh const 5', dict(adaptive_thresh_constant=5.0)),
    ('thresh const 10', dict(adaptive_thresh_constant=10.0)),
    ('win 3..53 step 10', dict(adaptive_thresh_win_size_max=53)),
    ('error corr 1.0', dict(error_correction_rate=1.0)),
    ('refine none', dict(corner_refinement='none')),
    ('refine subpixel', dict(corner_refinement='subpixel')),
    ('refine contour', dict(corner_refinement='contour')),
    ('refine apriltag', dict(corner_refinement='apriltag')),
]


def _reference(path):
    tags = []
    for line in path.read_text().splitlines():
        nums = [float(v) for v in re.findall(r'-?\d+(?:\.\d+)?', line)]
        if len(nums) == 9:
            tags.append(np.array(nums[1:]).reshape(4, 2) - 0.5)
    return tags


def _match(refs, dets, order_free):
    found, errs = 0, []
    for r in refs:
        dist = [np.linalg.norm(c.mean(axis=0) - r.mean(axis=0)) for c in dets]
        if not dist or min(dist) > 5.0:
            continue
        found += 1
        c = dets[int(np.argmin(dist))]
        if order_free:
            e = min((np.roll(cc, s, axis=0) - r for cc in (c, c[::-1]) for s in range(4)),
                    key=lambda x: float((x ** 2).sum()))
        else:
            e = c - r
        errs.append(e)
    return found, errs


def photo_images():
    if not PHOTOS.is_dir():
        return []
    return [(cv2.imread(str(j), cv2.IMREAD_GRAYSCALE), _reference(j.with_suffix('.txt')))
            for j in sorted(PHOTOS.glob('*.jpg'))]


def _facing(distance, yaw_deg, x, y):
    R = np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))[0]
    return Transform(R, np.array([x, y, distance]))


def render_images():
    cam = CameraModel.from_fov(640, 480, 60.0)
    out = []
    for dictionary, d0, dd, blur, seed in (('DICT_APRILTAG_36h11', 4.2, 0.4, 0.6, 7),
                                           ('DICT_APRILTAG_36h11', 1.0, 0.5, 0.8, 8),
                                           ('DICT_4X4_50', 2.0, 0.7, 0.7, 9)):
        rng = np.random.default_rng(seed)
        placements = []
        k = 0
        for row, y in enumerate((-0.9, -0.3, 0.3, 0.9)):
            for x in np.linspace(-1.4, 1.4, 6):
                dist = d0 + dd * row
                placements.append(MarkerPlacement(k, _facing(dist, rng.uniform(-50, 50), x * dist / 5.0,
                                                             y * dist / 5.0), 0.12))
                k += 1
        opts = RenderOptions(defocus_sigma_px=blur, read_noise=0.01, light_gradient=0.4)
        res = render_scene(cam, placements, dictionary, opts, rng)
        out.append((dictionary, res.gray, res.true_corners, set(res.visible_ids)))
    return out


class PlainOpenCV:
    """OpenCV's own detector, default parameters and dictionary tables (no wrapper), for comparison."""

    def __init__(self, name):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        if hasattr(cv2.aruco, 'ArucoDetector'):
            self._run = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers
        else:
            params = cv2.aruco.DetectorParameters_create()
            self._run = lambda g: cv2.aruco.detectMarkers(g, d, parameters=params)

    def detect(self, gray):
        corners, ids, _ = self._run(gray)
        ids = [] if ids is None else np.asarray(ids).ravel()
        return [Detection(int(i), np.asarray(c, float).reshape(4, 2), 0.0) for i, c in zip(ids, corners)]


def _make(dictionary, kw):
    return PlainOpenCV(dictionary) if kw is None else FiducialDetector(dictionary, DetectorSettings(**kw))


def _timed(detector, gray, repeats):
    out = detector.detect(gray)
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.process_time()
        detector.detect(gray)
        times.append(time.process_time() - t0)
    return out, float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--quick', action='store_true')
    ap.add_argument('--repeats', type=int, default=5, help='timing repeats per image (median)')
    args = ap.parse_args(argv)
    print(machine_line())
    photos = photo_images()
    renders = render_images()
    variants = VARIANTS[:3] if args.quick else VARIANTS
    print('OpenCV', cv2.__version__)
    print('%-20s | %-33s | %-33s' % ('', 'real photos (47 tags)', 'renders (72 markers)'))
    print('%-20s | %6s %8s %8s %8s | %6s %8s %8s %8s'
          % ('variant', 'recall', 'rms px', 'med px', 'cpu ms', 'recall', 'rms px', 'bias px', 'cpu ms'))
    for name, kw in variants:
        det = _make('DICT_APRILTAG_36h11', kw)
        found = total = 0
        errs, times = [], []
        for gray, refs in photos:
            dets, dt = _timed(det, gray, args.repeats)
            times.append(dt)
            f, e = _match(refs, [d.corners for d in dets if d.id == 0], True)
            found += f
            total += len(refs)
            errs += e
        ph = '(no shared data)'
        if photos:
            e = np.concatenate(errs)
            ph = '%3d/%-2d %8.3f %8.3f %8.1f' % (
                found, total, np.sqrt(np.mean(np.sum(e ** 2, 1))), np.median(np.linalg.norm(e, axis=1)),
                1e3 * np.median(times))
        rfound = rtotal = 0
        rerrs, rad, rtimes = [], [], []
        for dictionary, gray, truth, visible in renders:
            d2 = _make(dictionary, kw)
            dets, dt = _timed(d2, gray, args.repeats)
            rtimes.append(dt)
            rtotal += len(visible)
            for d in dets:
                if d.id in visible:
                    rfound += 1
                    e = d.corners - truth[d.id]
                    u = truth[d.id] - truth[d.id].mean(axis=0)
                    u /= np.linalg.norm(u, axis=1, keepdims=True)
                    rerrs.append(e)
                    rad.append((e * u).sum(axis=1))
        e = np.concatenate(rerrs)
        print('%-20s | %s | %3d/%-2d %8.3f %8.3f %8.1f'
              % (name, ph, rfound, rtotal, np.sqrt(np.mean(np.sum(e ** 2, 1))), np.mean(np.concatenate(rad)),
                 1e3 * np.median(rtimes)))


if __name__ == '__main__':
    main()
