# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The reported source covariance against the spread of estimates on repeated reverberant scenes.

For each geometry (``evaluation.scenes.random_scene(seed)``: room, RT60 0.3-0.5 s, source, 3 robot stops,
2 wireless microphones) the scene is rendered again with other signal and noise draws (its ``seed``
replaced, the geometry kept) and localized; per geometry the best source's reported covariance
(``SourceCluster.covariance``, averaged over the draws) is compared with the mean squared error of the
estimates about the true source: the ratio of traces (> 1: the covariance is conservative), and the share
of estimates inside their own 95 % ellipsoid (chi-square, 3 degrees of freedom). The quick form on
free-field scenes is ``test/acoustics/test_source_covariance.py``.

Measured (default arguments; Intel Xeon, 2 cores loaded by other work, 61 s): rms errors 0.021, 0.072,
0.149 m against reported sigmas (square root of the trace) 0.137, 0.321, 0.232 m: trace ratios 44, 19.7,
2.4; 96 % of the 24 estimates inside their 95 % ellipsoid.

Usage::

    python bench/source_covariance.py                        # 3 geometries x 8 draws (about 1 minute)
    python bench/source_covariance.py --geometries 3 5 7 --draws 12 --snr 0 --packets 2
"""

import argparse
from dataclasses import replace
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dynarray_ros.evaluation import scenes  # noqa: E402

#: 95 % quantile of the chi-square distribution with 3 degrees of freedom
CHI2_3_95 = 7.815


def _draws(geometry, n, snr_db, packets):
    """Estimates (n, 3), covariances (n, 3, 3) and the truth (3,) of ``n`` draws of one geometry."""
    est, cov, truth = [], [], None
    for k in range(n):
        sc = scenes.random_scene(geometry, n_locations=3, snr_db=snr_db, packets_per_location=packets)
        sc = replace(sc, seed=1000 * geometry + k)   # same geometry, new signal and noise
        result = scenes.localize_scene(sc, scenes.record_scene(sc), keep_localizer=True)
        best = result.localizer.sources()[0]
        est.append(best.centroid)
        cov.append(best.covariance)
        truth = sc.source_position
    return np.array(est), np.array(cov), truth


def main(argv=None):
    """Print, per geometry, the trace ratio and the 95 % coverage; then their overall values."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--geometries', type=int, nargs='+', default=[3, 5, 7])
    ap.add_argument('--draws', type=int, default=8)
    ap.add_argument('--snr', type=float, default=10.0, help='dB')
    ap.add_argument('--packets', type=int, default=3, help='packets per robot stop')
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    ratios, inside = [], []
    print('geometry  rms error (m)  reported sigma (m)  trace ratio  inside 95 %')
    for g in args.geometries:
        est, cov, truth = _draws(g, args.draws, args.snr, args.packets)
        err = est - truth
        mse = float(np.mean(np.sum(err ** 2, axis=1)))
        reported = float(np.trace(cov.mean(axis=0)))
        m2 = np.array([e @ np.linalg.solve(c, e) for e, c in zip(err, cov)])
        ratios.append(reported / mse)
        inside.extend(m2 <= CHI2_3_95)
        print(f'{g:8d}  {np.sqrt(mse):13.3f}  {np.sqrt(reported):18.3f}  {ratios[-1]:11.1f}  '
              f'{np.mean(m2 <= CHI2_3_95):10.0%}')
    print(f'trace ratio {min(ratios):.1f}-{max(ratios):.1f} (median {np.median(ratios):.1f}); '
          f'{np.mean(inside):.0%} of {len(inside)} estimates inside their 95 % ellipsoid; '
          f'{time.perf_counter() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
