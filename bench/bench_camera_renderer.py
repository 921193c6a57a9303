# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Benchmark of the simulator camera: render time, edge accuracy vs sample count, demosaic edge error.

Run: ``python bench/bench_camera_renderer.py`` (prints medians of repeated runs measured in this process).
"""

import argparse
import time

import cv2
import numpy as np

from machine_line import machine_line

from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.image_encoding import decode_image, DEMOSAIC_METHODS, encode_image


def _pose(rotvec, t):
    M = np.eye(4)
    M[:3, :3] = cv2.Rodrigues(np.asarray(rotvec, float))[0] @ np.diag([1.0, -1.0, -1.0])
    M[:3, 3] = t
    return M


SCENE = [MarkerPlacement(3, _pose((0, 0, 0), (-0.2, 0.0, 1.0)), 0.12),
         MarkerPlacement(7, _pose((0.3, 0.5, 0.2), (0.2, 0.05, 1.2)), 0.12),
         MarkerPlacement(9, _pose((0, 0.2, 0), (0.25, 0.1, 1.5)), 0.12),
         MarkerPlacement(11, _pose((0, -0.4, 0), (0.0, -0.15, 0.8)), 0.10)]
REALISTIC = dict(gamma=2.2, light_gradient=0.4, vignetting=0.2, defocus_sigma_px=0.7, bayer_pattern='rggb',
                 full_well_electrons=8000, read_noise=0.003)


def _median_time(fn, repeats, clock=time.perf_counter):
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--repeats', type=int, default=7)
    args = parser.parse_args()
    print(machine_line())
    cam = CameraModel.from_fov(640, 480, 60.0, [-0.2, 0.08, 0.001, -0.001, -0.01])
    t0 = time.perf_counter()
    cam.pixel_rays()
    print('per-camera ray cache (once): %.3f s' % (time.perf_counter() - t0))
    rng = np.random.default_rng(0)
    print('640x480 render, median of %d (wall clock; CPU time of this process, robust to machine load):'
          % args.repeats)
    base = None
    for n_markers in (0, 2, 4):
        for label, extra in (('clean', {}), ('realistic', REALISTIC)):
            opts = RenderOptions(**extra)

            def run():
                render_scene(cam, SCENE[:n_markers], 'DICT_4X4_50', opts, rng)

            t = _median_time(run, args.repeats)
            cpu = _median_time(run, args.repeats, time.process_time)
            base = cpu if base is None else base
            print('  %d markers, %-9s wall %.3f s, cpu %.3f s  (cpu x%.1f of the empty clean frame)'
                  % (n_markers, label, t, cpu, cpu / base))
    close = [MarkerPlacement(1, _pose((0.2, 0.3, 0.1), (0.0, 0.0, 0.35)), 0.12)]
    t = _median_time(lambda: render_scene(cam, close, 'DICT_4X4_50', RenderOptions(), rng), args.repeats)
    print('  1 marker filling ~half the frame (0.35 m): %.3f s' % t)

    # edge accuracy: coverage of every pixel vs a 2584-sample reference (fraction of a pixel = px of edge)
    clean = dict(background='uniform', background_level=0.5)

    def green(edge, first=13):
        opts = RenderOptions(samples_per_pixel=first, edge_samples_per_pixel=edge, **clean)
        img = render_scene(cam, SCENE, 'DICT_4X4_50', opts).image_bgr
        return img[..., 1].astype(float) / (255.0 * (0.85 - 0.04))

    ref = green(2584, 34)
    print('edge-pixel coverage error vs 2584 samples (8-bit quantisation alone: 0.0048 rms):')
    for edge in (34, 89, 233):
        d = green(edge) - ref
        t = _median_time(lambda: green(edge), 3)
        print('  %4d edge samples: max %.4f px, rms %.4f px, render %.3f s'
              % (edge, np.abs(d).max(), np.sqrt(np.mean(d[d != 0] ** 2)), t))

    # demosaic: gray-level error at the edges of rendered markers (gamma 2.2, sharp)
    opts = RenderOptions(gamma=2.2)
    truth = render_scene(cam, SCENE, 'DICT_4X4_50', opts)
    edges = cv2.dilate(cv2.Canny(truth.gray, 40, 120), np.ones((3, 3), np.uint8)) > 0
    data, step = encode_image(truth.image_bgr, 'bayer_rggb8')
    print('demosaic gray error at marker edges (rms gray levels):')
    for method in DEMOSAIC_METHODS:
        out = decode_image(data, 640, 480, step, 'bayer_rggb8', demosaic_method=method)
        t = _median_time(lambda: decode_image(data, 640, 480, step, 'bayer_rggb8', demosaic_method=method),
                         20)
        err = out.gray.astype(float) - truth.gray
        print('  %-10s %.2f  (decode %.2f ms)' % (method, np.sqrt(np.mean(err[edges] ** 2)), 1000 * t))


if __name__ == '__main__':
    main()
