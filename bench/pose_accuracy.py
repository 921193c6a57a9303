# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Marker pose accuracy vs distance (0.5-4 m) and viewing angle (0-70 deg), and whether 3 sigma covers it.

Each cell of the grid renders ``--trials`` single-marker scenes (0.12 m tag, random direction in the view,
the tag turned by the viewing angle about a random in-plane axis, realistic render options), detects the
tag, estimates its pose with ``marker_pose.estimate_marker_pose`` on the *calibrated* camera (board +
fiducial refinement, bench/vision_scenes.py) and compares the marker centre and the microphone point
(array-file offset (0, -0.1, 0) m) with the truth.

Coverage: the fraction of detections whose error e satisfies e^T C^-1 e <= 9 with C the predicted 3x3
covariance (``marker_pose.point_covariance``), i.e. the error lies inside the predicted 3-sigma
ellipsoid (97.1 % for an exact Gaussian model).  Three corner-noise models are compared:

* ``const``: 0.3 px for every corner (the localizer's default);
* ``fitted``: ``vision.uncertainty.CornerNoiseModel`` fitted (RMS) on a separate training set of renders with
  known true corners, as a function of the tag's side in pixels;
* ``fitted95``: the same, inflated so that 95 % of training corner errors are inside their 2D 95 % radius.

Usage::

    python bench/pose_accuracy.py [--trials 8] [--plot docs/figures/pose_accuracy.png]
"""

import argparse
import json
import math
from pathlib import Path
import sys
import time

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))
from vision_scenes import (board_calibration, calibrate_system, detect_frames, FiducialScene,  # noqa: E402
                           make_detector, MARKER_SIZE, true_camera)
from dynarray_ros.calibration.corner_noise import fit_corner_noise_model  # noqa: E402
from dynarray_ros.vision.marker_pose import (estimate_marker_pose, point_covariance,  # noqa: E402
                                             point_in_camera)
from dynarray_ros.vision.marker_quad import offset_quad, quad_side_px  # noqa: E402
from dynarray_ros.vision.uncertainty import CornerNoiseModel  # noqa: E402

DISTANCES = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
ANGLES = (0, 15, 30, 45, 60, 70)
MIC_OFFSET = np.array([0.0, -0.1, 0.0])


def viewed_pose(camera, distance, angle_deg, rng):
    """Return a marker pose (4, 4) ``distance`` m along a random in-view ray, turned ``angle_deg``."""
    margin = 0.2
    u = rng.uniform(margin, 1 - margin) * camera.width
    v = rng.uniform(margin, 1 - margin) * camera.height
    ray = np.append(camera.undistort_points(np.array([[u, v]]))[0], 1.0)
    ray /= np.linalg.norm(ray)
    t = ray * distance
    # face the camera centre (marker z toward -ray), marker y roughly up in the image
    z = -ray
    x = np.cross([0.0, -1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_face = np.stack([x, y, z], axis=1)
    phi = rng.uniform(0, 2 * np.pi)  # direction of the turning axis in the marker plane
    axis = np.array([math.cos(phi), math.sin(phi), 0.0])
    R_turn = cv2.Rodrigues(axis * math.radians(angle_deg))[0]
    R_roll = cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-0.3, 0.3)]))[0]
    T = np.eye(4)
    T[:3, :3] = R_face @ R_turn @ R_roll
    T[:3, 3] = t
    return T


def collect(camera_true, detector, distances, angles, trials, rng, marker_id=7):
    """Render and detect single-marker scenes; returns a list of dicts (cell, truth, detected corners)."""
    out = []
    for r in distances:
        for a in angles:
            for _ in range(trials):
                T = viewed_pose(camera_true, r, a, rng)
                scene = FiducialScene({marker_id: T}, MARKER_SIZE)
                frames, truths = detect_frames(scene, camera_true, detector, 1, rng, return_true=True)
                out.append({'distance': r, 'angle': a, 'T': T, 'corners': frames[0].get(marker_id),
                            'true_corners': truths[0].get(marker_id)})
    return out


def evaluate(samples, camera, edge_offset_px, sigma_fn, extra_cov=None):
    """
    Errors, predicted covariances and Mahalanobis distances of the detected samples.

    ``extra_cov(point_cam) -> (3, 3)`` is added to the corner-noise covariance (calibration uncertainty).
    """
    rows = []
    for s in samples:
        if s['corners'] is None:
            rows.append(None)
            continue
        c = offset_quad(s['corners'], edge_offset_px)
        pose = estimate_marker_pose(c, MARKER_SIZE, camera, sigma_fn(c))
        R, t = s['T'][:3, :3], s['T'][:3, 3]
        res = {}
        for name, p in (('centre', np.zeros(3)), ('mic', MIC_OFFSET)):
            e = point_in_camera(pose, p) - (R @ p + t)
            C = point_covariance(pose, p)
            if extra_cov is not None:
                C = C + extra_cov(point_in_camera(pose, p))
            try:
                d2 = float(e @ np.linalg.solve(C, e))
            except np.linalg.LinAlgError:
                d2 = float('inf')
            res[name] = (e, C, d2)
        rows.append(res)
    return rows


def summarize(samples, rows, distances, angles):
    """Per-cell table: detection rate, median/95th error (cm), predicted 3-sigma (cm), coverage."""
    table = []
    for r in distances:
        for a in angles:
            idx = [i for i, s in enumerate(samples) if s['distance'] == r and s['angle'] == a]
            det = [i for i in idx if rows[i] is not None]
            cell = {'distance': r, 'angle': a, 'n': len(idx), 'detected': len(det)}
            for name in ('centre', 'mic'):
                if not det:
                    continue
                err = np.array([np.linalg.norm(rows[i][name][0]) for i in det]) * 100
                pred = np.array([3 * math.sqrt(np.trace(rows[i][name][1])) for i in det]) * 100
                cov = np.mean([rows[i][name][2] <= 9.0 for i in det])
                cell[name] = {'median_err_cm': float(np.median(err)),
                              'p95_err_cm': float(np.percentile(err, 95)),
                              'median_pred3sigma_cm': float(np.median(pred)), 'coverage': float(cov)}
            table.append(cell)
    return table


def overall(rows, name):
    """Fraction of detections inside the 3-sigma ellipsoid, and the inflation k that would give 95 %."""
    d2 = np.array([r[name][2] for r in rows if r is not None])
    if not d2.size:
        return float('nan'), float('nan')
    # scaling the covariance by k^2 scales d by 1/k: the k putting the 95th percentile of d at 3
    k = max(1.0, float(np.percentile(np.sqrt(d2), 95)) / 3.0)
    return float(np.mean(d2 <= 9.0)), k


def plot(table, path, model_name):
    """Median error and median predicted 3-sigma vs distance for each angle (PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    angles = sorted({c['angle'] for c in table})
    for a in angles:
        cells = [c for c in table if c['angle'] == a and 'centre' in c]
        d = [c['distance'] for c in cells]
        line, = axes[0].semilogy(d, [c['centre']['median_err_cm'] for c in cells], 'o-', label=f'{a} deg')
        axes[0].semilogy(d, [c['centre']['median_pred3sigma_cm'] for c in cells], ':', color=line.get_color())
        axes[1].plot(d, [100 * c['centre']['coverage'] for c in cells], 'o-', label=f'{a} deg')
    axes[0].set_xlabel('distance (m)')
    axes[0].set_ylabel('marker centre error (cm)')
    axes[0].set_title('median error (solid), median predicted 3 sigma (dotted)', fontsize=9)
    axes[0].grid(alpha=0.3, which='both')
    axes[0].legend(fontsize=7)
    axes[1].axhline(95, color='r', lw=0.7)
    axes[1].set_ylim(0, 102)
    axes[1].set_xlabel('distance (m)')
    axes[1].set_ylabel('3-sigma coverage (%)')
    axes[1].set_title(f'model {model_name}', fontsize=9)
    axes[1].grid(alpha=0.3)
    fig.suptitle('0.12 m tag, 640x480 60 deg camera, calibrated', fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(trials=8, train_trials=4, seed=1, refinement=None, gamma=2.2, distances=DISTANCES, angles=ANGLES,
        log=print):
    """Run the whole study; returns a JSON-able dict."""
    t0 = time.time()
    rng = np.random.default_rng(seed)
    camera_true = true_camera()
    detector = make_detector(refinement, gamma)
    calib = board_calibration(rng, log=log)
    system = calibrate_system(rng, detector, calib=calib, log=log)
    for line in system.report(camera_true):
        log('  ' + line)
    log('  training set for the corner-noise model ...')
    train = collect(camera_true, detector, distances, angles, train_trials, rng, marker_id=9)
    det_c = [offset_quad(s['corners'], system.edge_offset_px) for s in train if s['corners'] is not None]
    true_c = [s['true_corners'] for s in train if s['corners'] is not None]
    models = {'const': CornerNoiseModel(0.3, 0.0),
              'fitted': fit_corner_noise_model(det_c, true_c),
              'fitted95': fit_corner_noise_model(det_c, true_c, coverage_quantile=0.95)}
    for k, m in models.items():
        log(f'  corner model {k}: floor {m.floor_px:.3f} px, scale {m.scale_px:.3f} px '
            f'at {m.reference_px:.0f} px')
    sides = np.array([quad_side_px(c) for c in det_c])
    errs = np.array([np.sqrt(np.mean(np.sum((d - t) ** 2, axis=1) / 2)) for d, t in zip(det_c, true_c)])
    bands = [(lo, hi) for lo, hi in ((0, 15), (15, 25), (25, 50), (50, 100), (100, 1000))
             if np.any((sides >= lo) & (sides < hi))]
    log('  training corner RMS error by tag side: ' + ', '.join(
        f'{lo:.0f}-{hi:.0f} px: {np.sqrt(np.mean(errs[(sides >= lo) & (sides < hi)] ** 2)):.3f} px'
        for lo, hi in bands))
    # the empirical model: fitted95, inflated until 3 sigma covers 95 % of the *training* pose errors
    train_rows = evaluate(train, camera_true, 0.0, models['fitted95'].sigma)
    _, k_train = overall(train_rows, 'centre')
    f95 = models['fitted95']
    models['empirical'] = CornerNoiseModel(f95.floor_px * k_train, f95.scale_px * k_train, f95.reference_px)
    log(f'  corner model empirical: fitted95 x {k_train:.2f} (from the training poses): floor '
        f'{models["empirical"].floor_px:.3f} px, scale {models["empirical"].scale_px:.3f} px')
    log('  test set ...')
    test = collect(camera_true, detector, distances, angles, trials, rng)
    result = {'trials': trials, 'train_trials': train_trials, 'edge_offset_px': system.edge_offset_px,
              'refined_fx': system.camera.fx, 'board_fx': system.board_camera.fx,
              'board_cx': system.board_camera.cx, 'board_cy': system.board_camera.cy,
              'intrinsic_std': system.intrinsic_std, 'focal_scale_std': system.refinement.focal_scale_std,
              'true_fx': camera_true.fx, 'models': {}, 'seconds': None}
    variants = (('true', camera_true, 0.0, None), ('calibrated', system.camera, system.edge_offset_px, None),
                ('calibrated+intrinsics', system.camera, system.edge_offset_px, system.intrinsics_covariance))
    for name, model in models.items():
        for cam_name, cam, offset, extra in variants:
            rows = evaluate(test, cam, offset, model.sigma, extra)
            cov_c, k_c = overall(rows, 'centre')
            cov_m, k_m = overall(rows, 'mic')
            key = f'{name}/{cam_name}'
            result['models'][key] = {'floor_px': model.floor_px, 'scale_px': model.scale_px,
                                     'coverage_centre': cov_c, 'coverage_mic': cov_m,
                                     'inflation_for_95_centre': k_c, 'inflation_for_95_mic': k_m,
                                     'table': summarize(test, rows, distances, angles)}
            log(f'  {key:32s}: 3-sigma coverage centre {100 * cov_c:.1f} % (x{k_c:.2f} would give 95 %), '
                f'mic {100 * cov_m:.1f} % (x{k_m:.2f})')
    result['detection_rate'] = float(np.mean([s['corners'] is not None for s in test]))
    result['seconds'] = time.time() - t0
    return result


def markdown_table(table):
    """Markdown rows: distance x angle -> median error / predicted 3 sigma (cm), coverage, detected."""
    angles = sorted({c['angle'] for c in table})
    lines = ['| distance | ' + ' | '.join(f'{a} deg' for a in angles) + ' |',
             '|---|' + '---|' * len(angles)]
    for r in sorted({c['distance'] for c in table}):
        cells = []
        for a in angles:
            c = next(c for c in table if c['distance'] == r and c['angle'] == a)
            if 'centre' not in c:
                cells.append(f'not detected (0/{c["n"]})')
            else:
                x = c['centre']
                cells.append(f'{x["median_err_cm"]:.2f} / {x["median_pred3sigma_cm"]:.2f}, '
                             f'{100 * x["coverage"]:.0f} %, {c["detected"]}/{c["n"]}')
        lines.append(f'| {r} m | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def main(argv=None):
    """Command-line entry point."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--trials', type=int, default=8)
    p.add_argument('--train-trials', type=int, default=4)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--refinement', default=None)
    p.add_argument('--gamma', type=float, default=2.2)
    p.add_argument('--plot', default=str(ROOT / 'docs' / 'figures' / 'pose_accuracy.png'))
    p.add_argument('--model', default='const/calibrated+intrinsics',
                   help='corner model / camera variant shown in the plot and table')
    p.add_argument('--json', default=None, help='write the results here')
    p.add_argument('--from-json', default=None, help='only re-print / re-plot earlier results')
    args = p.parse_args(argv)
    if args.from_json:
        result = json.loads(Path(args.from_json).read_text())
    else:
        result = run(args.trials, args.train_trials, args.seed, args.refinement, args.gamma)
    for k, m in result['models'].items():
        print(f'{k:32s}: 3-sigma coverage centre {100 * m["coverage_centre"]:.1f} % '
              f'(x{m["inflation_for_95_centre"]:.2f} for 95 %), mic {100 * m["coverage_mic"]:.1f} % '
              f'(x{m["inflation_for_95_mic"]:.2f})')
    key = args.model
    print(f'\ncorner model {key}: median centre error / median predicted 3 sigma (cm), 3-sigma coverage, '
          'detected')
    print(markdown_table(result['models'][key]['table']))
    if args.plot:
        plot(result['models'][key]['table'], Path(args.plot), args.model)
        print(f'wrote {args.plot}')
    if args.json and not args.from_json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    print(f'{result["seconds"]:.0f} s, detection rate {100 * result["detection_rate"]:.1f} %')
    return 0


if __name__ == '__main__':
    sys.exit(main())
