# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What limits the corners of small tags: per-side error and depth error of one 19 px tag at 3.49 m.

The far tag of the Figure 2 depth test at 2 m separation.  Every scene is a new still scene (realistic
render options of ``vision_scenes``, tilts and roll up to 10 deg, 2 cm jitter) seen by the true camera;
for each detector and render variant the script prints

* the mean outward offset of the four detected sides from the true sides (px; a constant is what the
  calibration's edge offset absorbs) and its scatter over scenes (what it cannot absorb);
* the scatter of a single side (px), which also tilts the pose;
* the marker's depth error (cm): mean, scatter, and the part a pure scale error predicts.

Usage::

    python bench/small_tag_corners.py                       # edge vs pattern fit, realistic renders
    python bench/small_tag_corners.py --variants all        # also each degradation switched off
    python bench/small_tag_corners.py --camera-demosaic     # corners from the camera's demosaic only
    python bench/small_tag_corners.py --timing              # CPU time of detect() with / without mosaic
"""

import argparse
from dataclasses import replace
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine_line import machine_line  # noqa: E402
from vision_scenes import DICTIONARY, facing_pose, make_detector, realistic_options, true_camera  # noqa: E402
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene  # noqa: E402
from dynarray_ros.vision.marker_quad import side_offsets  # noqa: E402
from dynarray_ros.vision.marker_pose import estimate_marker_pose  # noqa: E402

VARIANTS = {
    'realistic': {},
    'no Bayer mosaic': dict(bayer_pattern=None),
    'no sensor noise': dict(full_well_electrons=None, read_noise=0.0),
    'linear camera (gamma 1)': dict(gamma=1.0),
    'uniform backdrop, even light': dict(background='uniform', light_gradient=0.0, vignetting=0.0),
    'renderer 64/233 samples': dict(samples_per_pixel=64, edge_samples_per_pixel=233),
    'all of these off': dict(bayer_pattern=None, full_well_electrons=None, read_noise=0.0, gamma=1.0,
                             background='uniform', light_gradient=0.0, vignetting=0.0),
}


def study(detector, overrides, n_scenes=24, depth=3.49, size=0.12, seed=5, use_mosaic=True):
    """
    Per-scene side offsets (n, 4) px, depth errors (n,) m and scale-predicted depth errors (n,) m.

    ``use_mosaic``: the detector also gets the raw Bayer mosaic (as ``mic_localizer`` does for a
    ``bayer_*8`` camera); False: only the camera's demosaiced grey image.
    """
    rng = np.random.default_rng(seed)
    cam = true_camera()
    offsets, dz, pred = [], [], []
    for _ in range(n_scenes):
        pos = np.array([0.1, 0.0, depth]) + rng.uniform(-0.02, 0.02, 3) * [1.0, 5.0, 1.0]
        T = facing_pose(pos, rng.uniform(-10, 10, 2), rng.uniform(-10, 10))
        opts = replace(realistic_options(rng), **overrides)
        res = render_scene(cam, [MarkerPlacement(8, T, size)], DICTIONARY, opts, rng)
        raw = use_mosaic and res.bayer is not None
        dets = detector.detect(res.gray, res.bayer, opts.bayer_pattern) if raw else detector.detect(res.gray)
        found = {d.id: d for d in dets}
        if 8 not in found:
            continue
        true = res.true_corners[8]
        o = side_offsets(found[8].corners, true)
        side = float(np.mean(np.linalg.norm(true - np.roll(true, -1, axis=0), axis=1)))
        pose = estimate_marker_pose(found[8].corners, size, cam, 0.1)
        offsets.append(o)
        dz.append(pose.translation[2] - pos[2])
        pred.append(-pos[2] * 2.0 * o.mean() / side)
    return np.array(offsets), np.array(dz), np.array(pred)


def timing(depth=3.49, n_scenes=8, repeats=5, seed=5):
    """Median CPU time (s) of one ``detect`` per scene: camera's demosaic only vs with the raw mosaic."""
    rng = np.random.default_rng(seed)
    cam = true_camera()
    det = make_detector(None, 2.2)
    out = {'demosaiced': [], 'raw mosaic': []}
    for _ in range(n_scenes):
        pos = np.array([0.1, 0.0, depth]) + rng.uniform(-0.02, 0.02, 3)
        T = facing_pose(pos, rng.uniform(-10, 10, 2), rng.uniform(-10, 10))
        res = render_scene(cam, [MarkerPlacement(8, T, 0.12)], DICTIONARY, realistic_options(rng), rng)
        for name, call in (('demosaiced', lambda: det.detect(res.gray)),
                           ('raw mosaic', lambda: det.detect(res.gray, res.bayer, 'rggb'))):
            times = []
            for _ in range(repeats):
                t0 = time.process_time()
                call()
                times.append(time.process_time() - t0)
            out[name].append(float(np.median(times)))
    return {k: float(np.median(v)) for k, v in out.items()}


def main(argv=None):
    """Command-line entry point."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--scenes', type=int, default=24)
    p.add_argument('--variants', default='realistic', help="'all' or a comma-separated list of names")
    p.add_argument('--depth', type=float, default=3.49, help='tag distance, m (3.49: 19 px; 1.5: 44 px)')
    p.add_argument('--camera-demosaic', action='store_true',
                   help="detect on the camera's demosaiced grey image only (no raw mosaic)")
    p.add_argument('--timing', action='store_true', help='CPU time of detect() with and without the mosaic')
    args = p.parse_args(argv)
    print(machine_line())
    if args.timing:
        t = timing(args.depth)
        print(f'tag at {args.depth} m, one 640x480 image, median CPU time per detect(): '
              f'demosaiced {1000 * t["demosaiced"]:.1f} ms, raw mosaic {1000 * t["raw mosaic"]:.1f} ms '
              f'(ratio {t["raw mosaic"] / t["demosaiced"]:.2f})')
        return 0
    names = list(VARIANTS) if args.variants == 'all' else args.variants.split(',')
    print(f'tag at {args.depth} m')
    print('| corners | renders | scenes | mean side offset (px) | sd over scenes (px) | single side sd (px) '
          '| depth error mean (cm) | sd (cm) | sd a scale error predicts (cm) |')
    print('|---|---|---|---|---|---|---|---|---|')
    for refine, max_side in (('edge', 0.0), ('edge + pattern fit', 80.0)):
        for name in names:
            over = VARIANTS[name]
            det = make_detector(None, 1.0 if over.get('gamma') == 1.0 else 2.2,
                                model_refine_max_side_px=max_side)
            o, dz, pred = study(det, over, args.scenes, depth=args.depth, use_mosaic=not args.camera_demosaic)
            print(f'| {refine} | {name} | {len(dz)} | {o.mean():+.4f} | {o.mean(axis=1).std():.4f} | '
                  f'{o.std():.4f} | {100 * dz.mean():+.2f} | {100 * dz.std():.2f} | {100 * pred.std():.2f} |',
                  flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
