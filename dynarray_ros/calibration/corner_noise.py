# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The corner noise model, fitted on images with known true corners (renders).

Its corner sigma is what :func:`~dynarray_ros.vision.marker_pose.estimate_marker_pose` propagates into
the pose covariance, so fitting it on renders keeps that covariance honest.
"""

import math
from typing import Optional, Sequence

import numpy as np

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.vision.marker_quad import quad_side_px
from dynarray_ros.vision.uncertainty import CornerNoiseModel


def fit_corner_noise_model(detected: Sequence[np.ndarray], true: Sequence[np.ndarray],
                           reference_px: float = 40.0, coverage_quantile: Optional[float] = None
                           ) -> CornerNoiseModel:
    """
    Fit :class:`CornerNoiseModel` to corner errors measured on images with known true corners.

    Parameters
    ----------
    detected, true : sequences of ndarray (4, 2)
        Detected and true corners of the same markers, px.
    reference_px : float
        The model's reference side, px.
    coverage_quantile : float or None
        ``None`` fits the RMS error (a Gaussian sigma).  A value such as 0.95 instead inflates the model so
        that this fraction of per-corner errors (2D norm) lies within ``2.448 sigma`` -- the 2D 95 %
        radius -- which makes the model robust to heavy tails from blur and aliasing.

    Returns
    -------
    CornerNoiseModel

    """
    if len(detected) != len(true) or len(detected) < 4:
        raise CalibrationError('need at least 4 detected/true corner sets of equal count')
    sides, errs = [], []
    for d, t in zip(detected, true):
        d = np.asarray(d, dtype=np.float64).reshape(4, 2)
        t = np.asarray(t, dtype=np.float64).reshape(4, 2)
        L = quad_side_px(d)
        for k in range(4):
            sides.append(L)
            errs.append(d[k] - t[k])
    sides = np.asarray(sides)
    errs = np.asarray(errs)
    # per-axis squared error: E[e_x^2] = sigma^2 = floor^2 + scale^2 (ref/L)^2 -> linear in 1/L^2
    e2 = 0.5 * np.sum(errs ** 2, axis=1)
    A = np.stack([np.ones_like(sides), (reference_px / sides) ** 2], axis=1)
    coef, *_ = np.linalg.lstsq(A, e2, rcond=None)
    coef = np.clip(coef, 1e-8, None)
    model = CornerNoiseModel(float(math.sqrt(coef[0])), float(math.sqrt(coef[1])), reference_px)
    if coverage_quantile is not None:
        sig = np.array([math.hypot(model.floor_px, model.scale_px * reference_px / L) for L in sides])
        ratio = np.linalg.norm(errs, axis=1) / sig
        chi2_2d = math.sqrt(-2.0 * math.log(1.0 - coverage_quantile))
        k = max(float(np.quantile(ratio, coverage_quantile)) / chi2_2d, 1.0)
        model = CornerNoiseModel(model.floor_px * k, model.scale_px * k, reference_px)
    return model
