# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Reproduce Figure 2 of the paper: inter-fiducial distance error vs separation, on rendered images.

Procedure (what a user does on the robot):

1. intrinsics from rendered chessboard views (``calibration.calibrate_intrinsics``; never the true camera);
2. the paper's focal-length refinement on a separate set of rendered fiducial scenes at known separations
   (``calibration.refine_focal_length``, fitting the focal length and the detector's edge offset);
3. the two tests of Figure 2 with 0.12 m markers (config/array.yaml):
   *depth*: marker A at 1.5 m, marker B 0.28 m beside it (their prints must not overlap) and moved away
   along the optical axis until the centre separation is s (at s = 2 m, B is 3.48 m away); *horizontal*:
   both at 1.5 m, s apart.

Every trial is a new still scene (poses jittered by 2 cm, tilts and roll up to 10 deg, new light, blur and
backdrop) seen for ``--frames`` frames; a frame's error is measured - true distance, and the frame-averaged
error uses the mean marker positions over the frames (the robot is still; the tracker fuses sightings).

Usage::

    python bench/figure2.py                       # the headline study, writes docs/figures/figure2.png
    python bench/figure2.py --compare             # every corner refinement, with/without linearization
    python bench/figure2.py --marker-size 0.2     # what a bigger tag would give
    python bench/figure2.py --resolution 2        # what a 1280x960 camera would give
"""

import argparse
import json
import math
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vision_scenes import (board_calibration, calibrate_system, detect_frames, facing_pose,  # noqa: E402
                           FiducialScene, make_detector, MARKER_SIZE, realistic_options, TRUE_D)
from dynarray_ros.calibration.focal_refinement import marker_centres  # noqa: E402
from dynarray_ros.vision.camera_model import CameraModel  # noqa: E402
import vision_scenes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEPTH_SEPARATIONS = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
HORIZONTAL_SEPARATIONS = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
BASE_DEPTH = 1.5
MOUNT_MARGIN = 0.02  # m of mount plate around the quiet zone (vision_scenes.realistic_options)
GROSS_ERROR = 0.05  # m


def study_camera(resolution=1):
    """Return the simulated 60 deg camera at 640x480 times ``resolution``."""
    return CameraModel.from_fov(640 * resolution, 480 * resolution, 60.0, D=TRUE_D,
                                distortion_model='plumb_bob', frame_id='camera_optical')


def default_side_offset(marker_size):
    """
    Sideways centre distance of the depth test's tags, m: their prints must not overlap in the image.

    Each print is the tag, a one-cell quiet zone (marker_size / 6 for 4x4 tags) and the mount plate; two
    prints a print-width apart just touch in the image whatever their depths, so 8 cm more leave room for
    the 2 cm jitter and 10 deg tilts: 0.28 m for 0.12 m tags.  (0.2 m, used before, hid part of the far
    tag's quiet zone behind the near tag's mount in about half of the trials.)
    """
    return 2.0 * (marker_size / 2.0 + marker_size / 6.0 + MOUNT_MARGIN) + 0.08


def pair_scene(test, separation, rng, marker_size, side_offset=None):
    """Build a two-marker scene of the depth or the horizontal test at centre separation ``separation`` m."""
    jitter = lambda: rng.uniform(-0.02, 0.02, 3)  # noqa: E731
    y = rng.uniform(-0.1, 0.1)
    if test == 'depth':
        side = default_side_offset(marker_size) if side_offset is None else float(side_offset)
        a = np.array([-side / 2, y, BASE_DEPTH])
        b = np.array([side / 2, y, BASE_DEPTH + math.sqrt(max(separation ** 2 - side ** 2, 0.0))])
    else:
        a = np.array([-separation / 2, y, BASE_DEPTH])
        b = np.array([separation / 2, y, BASE_DEPTH])
    a, b = a + jitter(), b + jitter()
    # keep the requested separation exactly: move B along A->B
    b = a + (b - a) * separation / np.linalg.norm(b - a)
    poses = {7: facing_pose(a, rng.uniform(-10, 10, 2), rng.uniform(-10, 10)),
             8: facing_pose(b, rng.uniform(-10, 10, 2), rng.uniform(-10, 10))}
    return FiducialScene(poses, marker_size)


def measure(system, detector, camera_true, test, separation, trials, frames, rng, marker_size,
            side_offset=None):
    """
    Frame errors and frame-averaged errors (m) of ``trials`` scenes; missing detections counted.

    ``detector`` is the calibrated one (the fitted edge offset set in its ``DetectorSettings``, as the node
    runs it), so the corners go to the pose solver unchanged.
    """
    frame_err, avg_err, missing = [], [], 0
    for _ in range(trials):
        scene = pair_scene(test, separation, rng, marker_size, side_offset)
        found = detect_frames(scene, camera_true, detector, frames, rng)
        centres = [marker_centres(f, system.camera, system.marker_size) for f in found]
        centres = [c for c in centres if 7 in c and 8 in c]
        missing += frames - len(centres)
        if not centres:
            continue
        true = scene.distance(7, 8)
        frame_err += [float(np.linalg.norm(c[7] - c[8])) - true for c in centres]
        m7 = np.mean([c[7] for c in centres], axis=0)
        m8 = np.mean([c[8] for c in centres], axis=0)
        avg_err.append(float(np.linalg.norm(m7 - m8)) - true)
    return np.array(frame_err), np.array(avg_err), missing


def expected_mae(mean, std, k):
    """E|X| for X ~ N(mean, std^2 / k): the MAE after averaging k independent viewpoints, same units."""
    s = std / math.sqrt(k)
    if s <= 0:
        return abs(mean)
    z = mean / s
    return s * math.sqrt(2 / math.pi) * math.exp(-0.5 * z * z) + mean * math.erf(z / math.sqrt(2))


def run(refinement=None, gamma=2.2, trials=10, frames=4, seed=0, marker_size=MARKER_SIZE, resolution=1,
        calib=None, tests=('depth', 'horizontal'), depth_seps=DEPTH_SEPARATIONS,
        horizontal_seps=HORIZONTAL_SEPARATIONS, n_board_views=15, n_ref_scenes=8, ref_frames=3,
        board_spp=16, side_offset=None, pattern_fit=True, prior_inflation=2.0, log=print):
    """Calibrate on renders, then run both tests; returns a JSON-able dict of the results (cm)."""
    t0 = time.time()
    rng = np.random.default_rng(seed)
    camera_true = study_camera(resolution)
    extra = {} if pattern_fit else {'model_refine_max_side_px': 0.0}
    detector = make_detector(refinement, gamma, **extra)
    if calib is None:
        calib = board_calibration(rng, n_board_views, camera_true=camera_true, samples_per_pixel=board_spp,
                                  log=log)
    system = calibrate_system(rng, detector, n_ref_scenes=n_ref_scenes, ref_frames=ref_frames,
                              camera_true=camera_true, calib=calib, marker_size=marker_size,
                              prior_inflation=prior_inflation, log=log)
    for line in system.report(camera_true):
        log('  ' + line)
    ref = system.refinement
    out = {'refinement': refinement or 'default', 'gamma': gamma, 'marker_size': marker_size,
           'pattern_fit': pattern_fit,
           'side_offset': default_side_offset(marker_size) if side_offset is None else side_offset,
           'resolution': [camera_true.width, camera_true.height], 'trials': trials, 'frames': frames,
           'calibration': {'board_fx': system.board_camera.fx, 'board_fy': system.board_camera.fy,
                           'board_cx': system.board_camera.cx, 'board_cy': system.board_camera.cy,
                           'board_rms_px': system.board_rms_px, 'true_fx': camera_true.fx,
                           'refined_fx': system.camera.fx, 'edge_offset_px': system.edge_offset_px,
                           'refinement_mae_before_cm': 100 * float(np.mean(np.abs(ref.errors_before))),
                           'refinement_mae_after_cm': 100 * float(np.mean(np.abs(ref.errors_after))),
                           'focal_scale': ref.focal_scale, 'focal_scale_std': ref.focal_scale_std},
           'tests': {}}
    # what the node runs after calibration: the same detector with the fitted edge offset
    calibrated = make_detector(refinement, gamma, edge_offset_px=system.edge_offset_px, **extra)
    for test in tests:
        rows = []
        for s in (depth_seps if test == 'depth' else horizontal_seps):
            fe, ae, miss = measure(system, calibrated, camera_true, test, s, trials, frames, rng, marker_size,
                                   side_offset)
            row = {'separation': s, 'n_frames': int(fe.size), 'missing_frames': int(miss),
                   'frame_mae_cm': 100 * float(np.mean(np.abs(fe))) if fe.size else float('nan'),
                   'frame_mean_cm': 100 * float(np.mean(fe)) if fe.size else float('nan'),
                   'frame_std_cm': 100 * float(np.std(fe)) if fe.size else float('nan'),
                   'avg_mae_cm': 100 * float(np.mean(np.abs(ae))) if ae.size else float('nan'),
                   'avg_mean_cm': 100 * float(np.mean(ae)) if ae.size else float('nan'),
                   'avg_std_cm': 100 * float(np.std(ae, ddof=1)) if ae.size > 1 else float('nan'),
                   'avg_errors_cm': [round(100 * float(e), 3) for e in ae]}
            # gross failures (> 5 cm, what the tracker's outlier gate rejects) reported separately
            good = fe[np.abs(fe) <= GROSS_ERROR]
            row['gross_frames'] = int(fe.size - good.size)
            row['frame_mae_inliers_cm'] = 100 * float(np.mean(np.abs(good))) if good.size else float('nan')
            row['frame_median_abs_cm'] = 100 * float(np.median(np.abs(fe))) if fe.size else float('nan')
            if ae.size > 1:
                row['mae_4_viewpoints_cm'] = expected_mae(row['avg_mean_cm'], row['avg_std_cm'], 4)
            rows.append(row)
            log(f'  {test:10s} s={s:.2f} m: frame MAE {row["frame_mae_cm"]:.2f} cm '
                f'(mean {row["frame_mean_cm"]:+.2f}, sd {row["frame_std_cm"]:.2f}), '
                f'{frames}-frame avg MAE {row["avg_mae_cm"]:.2f} cm, '
                f'missing {miss}/{trials * frames}, gross (> 5 cm) {row["gross_frames"]}, '
                f'MAE without them {row["frame_mae_inliers_cm"]:.2f} cm')
        out['tests'][test] = rows
    out['seconds'] = time.time() - t0
    return out


def demosaic_comparison(n_scenes=30, seed=11, methods=('bilinear', 'edge_aware', 'vng'), gamma=2.2,
                        refinement=None, pattern_fit=True):
    """
    Inter-fiducial distance error (m) per demosaic method on the same scenes and noise (true camera).

    Depth pairs 0.5-1.5 m apart, the near tag at 1.5 m; returns {method: errors (n_scenes,)} (NaN when a
    tag was missed).  ``pattern_fit=False``: the edge fit alone.
    """
    camera = study_camera()
    detector = make_detector(refinement, gamma, **({} if pattern_fit else {'model_refine_max_side_px': 0.0}))
    out = {}
    for method in methods:
        rng = np.random.default_rng(seed)
        errors = []
        for _ in range(n_scenes):
            d = rng.uniform(0.5, 1.5)
            a = np.array([-0.1, 0.0, BASE_DEPTH]) + rng.uniform(-0.02, 0.02, 3)
            b = np.array([0.1, 0.0, BASE_DEPTH + d]) + rng.uniform(-0.02, 0.02, 3)
            scene = FiducialScene({7: facing_pose(a, rng.uniform(-10, 10, 2), rng.uniform(-10, 10)),
                                   8: facing_pose(b, rng.uniform(-10, 10, 2), rng.uniform(-10, 10))})
            # the demosaic under test is the camera's: the detector sees only its grey image
            frames = detect_frames(scene, camera, detector, 1, rng,
                                   options_fn=lambda r: realistic_options(r, demosaic_method=method),
                                   use_mosaic=False)
            c = marker_centres(frames[0], camera, MARKER_SIZE)
            errors.append(np.linalg.norm(c[7] - c[8]) - scene.distance(7, 8) if 7 in c and 8 in c else np.nan)
        out[method] = np.array(errors)
    return out


def plot(result, path):
    """Write the Figure 2 reproduction (two panels) as PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 7.2))
    titles = {'depth': f'translation away from the camera (A at {BASE_DEPTH} m)',
              'horizontal': f'horizontal translation at {BASE_DEPTH} m'}
    for ax, test in zip(axes, ('depth', 'horizontal')):
        rows = result['tests'].get(test, [])
        if not rows:
            continue
        s = np.array([r['separation'] for r in rows])
        for r in rows:
            ax.plot(np.full(len(r['avg_errors_cm']), r['separation']), r['avg_errors_cm'], '.', color='0.7')
        ax.errorbar(s, [r['frame_mean_cm'] for r in rows], yerr=[r['frame_std_cm'] for r in rows], fmt='o-',
                    capsize=3, label='single frame: mean +- sd')
        ax.plot(s, [r['avg_mae_cm'] for r in rows], 's--', label=f'{result["frames"]}-frame average: MAE')
        ax.axhline(0.0, color='k', lw=0.5)
        ax.axhline(0.5, color='r', lw=0.5, ls=':')
        ax.axhline(-0.5, color='r', lw=0.5, ls=':')
        ax.set_title(titles[test], fontsize=10)
        ax.set_ylabel('measured - true distance (cm)')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel('inter-fiducial distance (m)')
    w, h = result['resolution']
    fig.suptitle(f'Figure 2 reproduction: {w}x{h}, 60 deg, {result["marker_size"]:.2f} m tags, '
                 f'refinement {result["refinement"]}, gamma {result["gamma"]}', fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    """Command-line entry point."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--refinement', default=None, help='corner refinement (default: the detector default)')
    p.add_argument('--gamma', type=float, default=2.2, help='linearize this encoding gamma before detection')
    p.add_argument('--trials', type=int, default=10)
    p.add_argument('--frames', type=int, default=4)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--marker-size', type=float, default=MARKER_SIZE)
    p.add_argument('--resolution', type=int, default=1, help='image size multiplier of 640x480')
    p.add_argument('--compare', action='store_true', help='every refinement x gamma 1 / 2.2 (depth test)')
    p.add_argument('--demosaic', action='store_true', help='distance error per Bayer demosaic method')
    p.add_argument('--ref-scenes', type=int, default=8, help='fiducial refinement scenes')
    p.add_argument('--ref-frames', type=int, default=3, help='frames per refinement scene')
    p.add_argument('--depth-seps', default=None, help='comma-separated depth separations, m')
    p.add_argument('--horizontal-seps', default=None, help='comma-separated horizontal separations, m')
    p.add_argument('--side-offset', type=float, default=None,
                   help='sideways distance of the depth test tags, m (default: prints do not overlap)')
    p.add_argument('--prior-inflation', type=float, default=2.0,
                   help='focal prior of the refinement: board sigma(fx) times this (small: keep board fx)')
    p.add_argument('--no-pattern-fit', action='store_true',
                   help="edge fit only (DetectorSettings.model_refine_max_side_px = 0)")
    p.add_argument('--camera-demosaic', action='store_true',
                   help='detect on the camera\'s demosaiced grey image only, without the raw Bayer mosaic')
    p.add_argument('--plot', default=str(ROOT / 'docs' / 'figures' / 'figure2.png'), help="'' for none")
    p.add_argument('--json', default=None, help='write the results here')
    args = p.parse_args(argv)
    if args.camera_demosaic:
        vision_scenes.USE_MOSAIC = False
    if args.demosaic:
        for gamma in (1.0, 2.2):
            res = demosaic_comparison(args.trials, args.seed + 11, gamma=gamma)
            print(f'linearize gamma {gamma}: ' + ', '.join(
                f'{m}: MAE {100 * np.nanmean(np.abs(e)):.2f} cm (mean {100 * np.nanmean(e):+.2f}, '
                f'missed {int(np.sum(np.isnan(e)))})' for m, e in res.items()))
        return 0
    if args.compare:
        rng = np.random.default_rng(args.seed)
        calib = board_calibration(rng)
        results = []
        for gamma in (1.0, 2.2):
            for ref in ('none', 'subpixel', 'contour', 'apriltag', 'edge'):
                print(f'refinement {ref}, linearize gamma {gamma}')
                results.append(run(ref, gamma, args.trials, args.frames, args.seed + 1, args.marker_size,
                                   args.resolution, calib, tests=('depth', 'horizontal'),
                                   depth_seps=(1.0, 2.0), horizontal_seps=(1.5,)))
        print('\n| refinement | linearize gamma | refined fx (true 554.26) | edge offset px | '
              'depth 1 m: MAE (mean) cm | depth 2 m: MAE (mean) cm | horizontal 1.5 m: MAE (mean) cm | '
              'missing frames |')
        print('|---|---|---|---|---|---|---|---|')
        for r in results:
            rows = r['tests']['depth'] + r['tests']['horizontal']
            cells = ' | '.join(f'{x["frame_mae_cm"]:.2f} ({x["frame_mean_cm"]:+.2f})' for x in rows)
            miss = sum(x['missing_frames'] for x in rows)
            print(f'| {r["refinement"]} | {r["gamma"]} | {r["calibration"]["refined_fx"]:.2f} | '
                  f'{r["calibration"]["edge_offset_px"]:+.3f} | {cells} | {miss} |')
        if args.json:
            Path(args.json).write_text(json.dumps(results, indent=1))
        return 0
    seps = {}
    if args.depth_seps:
        seps['depth_seps'] = tuple(float(x) for x in args.depth_seps.split(','))
    if args.horizontal_seps:
        seps['horizontal_seps'] = tuple(float(x) for x in args.horizontal_seps.split(','))
    result = run(args.refinement, args.gamma, args.trials, args.frames, args.seed, args.marker_size,
                 args.resolution, n_ref_scenes=args.ref_scenes, ref_frames=args.ref_frames,
                 side_offset=args.side_offset, pattern_fit=not args.no_pattern_fit,
                 prior_inflation=args.prior_inflation, **seps)
    if args.plot:
        plot(result, Path(args.plot))
        print(f'wrote {args.plot}')
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    print(f'{result["seconds"]:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
