# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The source covariance against the spread of estimates over repeated scenes (same geometry, new noise)."""

import numpy as np
import pytest

from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec
from test_source_localization import C, free_field, FS, N, NAMES

GRID = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
SOURCE = np.array([0.7, -0.4, 1.1])
WIRELESS = np.array([[-1.5, 1.2, 0.4], [1.4, 1.5, 0.9]])
BASES = [np.array([x, y, 1.2]) for x, y in ((-0.9, 0.6), (1.1, -1.3), (-0.2, -1.4))]
#: repeated scenes: enough for the mean squared error to within about +-30 % (chi-square, 3 x 24 dof)
N_SCENES = 24
#: 99 % quantile of the chi-square distribution with 3 degrees of freedom
CHI2_3_99 = 11.34
#: the covariance is conservative: measured 7.0x (0 dB, one packet per pose) and 6.8x (10 dB, three
#: packets) the mean squared error of these scenes; a size within this factor above it is consistent.
#: The refinement's 2.5 cm sub-cell lattice (subdivisions 4) took the rms error from 0.064 to 0.041-0.043 m
#: while the covariance (the cluster's posterior spread, lattice-independent) shrank by 17 %: with 3
#: subdivisions the factor was 3.5x / 3.6x
MAX_RATIO = 8.0
#: with the microphones claimed to 5 mm the delay fit (``acoustics.delay_fit``) moves each estimate off the
#: lattice: rms error 0.041 -> 0.022 m (0 dB) and 0.043 -> 0.012 m (10 dB), while the covariance, the
#: cluster's posterior, stays as it is (it has to span a rival lobe where there is one): measured 21x /
#: 70x the mean squared error; it must stay on the safe side
MAX_RATIO_FITTED = 100.0
#: rms error (m) the fitted estimates must beat (the lattice's were 0.041-0.043 m)
MAX_RMS_FITTED = 0.03


def _scene(seed, snr_db, packets, sigma=0.0):
    """
    Estimate and covariance of the best source of one scene: three robot poses and two wireless mics, each
    microphone claimed to ``sigma`` m (0: exact, as they are).
    """
    rng = np.random.default_rng(seed)
    loc = SourceLocalizer(GRID, FS, C)
    stamp = 0.0
    for base in BASES:
        mics = np.array([base + [0, 0.15, 0], base - [0, 0.15, 0], WIRELESS[0], WIRELESS[1]])
        known = {n: KnownMicrophone(n, i, mics[i], sigma) for i, n in enumerate(NAMES)}
        for _ in range(packets):
            result = loc.process_packet(free_field(SOURCE, mics, rng, snr_db=snr_db), NAMES, stamp, known)
            stamp += N / FS
    return result.best.centroid, result.best.covariance


@pytest.mark.parametrize('sigma', [0.0, 0.005])
@pytest.mark.parametrize('snr_db, packets', [(0.0, 1), (10.0, 3)])
def test_reported_covariance_matches_the_spread_of_repeated_estimates(snr_db, packets, sigma):
    runs = [_scene(100 + k, snr_db, packets, sigma) for k in range(N_SCENES)]
    err = np.array([e for e, _ in runs]) - SOURCE
    covs = np.array([c for _, c in runs])
    for c in covs:
        assert np.all(np.linalg.eigvalsh(c) > 0)
    mahalanobis2 = np.array([e @ np.linalg.solve(c, e) for e, c in zip(err, covs)])
    assert mahalanobis2.max() < CHI2_3_99          # every estimate inside its 99 % ellipsoid
    assert mahalanobis2.mean() <= 3.0               # not over-confident (3: calibrated)
    ratio = np.trace(covs.mean(axis=0)) / np.mean(np.sum(err ** 2, axis=1))
    assert 1.0 <= ratio <= (MAX_RATIO if sigma == 0.0 else MAX_RATIO_FITTED)
    if sigma > 0.0:
        assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < MAX_RMS_FITTED
