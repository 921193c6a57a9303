# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Camera intrinsics and lens distortion from views of a chessboard or ChArUco board.

With the RMS reprojection error in pixels and the parameters' standard deviations.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.calibration.board import BoardDetection
from dynarray_ros.vision.camera_model import CameraModel


DISTORTION_MODELS = ('plumb_bob', 'rational_polynomial', 'equidistant')


@dataclass
class IntrinsicCalibration:
    """
    Result of :func:`calibrate_intrinsics`.

    Attributes
    ----------
    camera : CameraModel
        The estimated intrinsics ``K`` (3, 3) px and distortion ``D`` (n,).
    rms_px : float
        RMS reprojection error over all used corners, px.
    per_view_rms_px : ndarray, shape (n_views,)
        RMS reprojection error of each used view, px.
    labels : list of str
        The used views.
    rejected : list of str
        Views dropped as outliers (per-view RMS above ``outlier_factor`` x median).
    intrinsic_std : dict
        One-sigma standard deviations of ``fx, fy, cx, cy`` (px) when OpenCV provides them.
    board_poses : list of (rvec (3,), tvec (3,))
        Board pose in each used view (board -> camera), rad and m.

    """

    camera: CameraModel
    rms_px: float
    per_view_rms_px: np.ndarray
    labels: List[str]
    rejected: List[str] = field(default_factory=list)
    intrinsic_std: Dict[str, float] = field(default_factory=dict)
    board_poses: list = field(default_factory=list)


def calibrate_intrinsics(detections: Sequence[BoardDetection], image_size: Tuple[int, int],
                         distortion_model: str = 'plumb_bob', radial_coefficients: Optional[int] = None,
                         fix_principal_point: bool = False, fix_aspect_ratio: bool = False,
                         zero_tangential: bool = False, outlier_factor: Optional[float] = 3.0,
                         min_views: int = 4) -> IntrinsicCalibration:
    """
    Estimate intrinsics and distortion from board views (Zhang's method, OpenCV's implementation).

    Parameters
    ----------
    detections : sequence of BoardDetection
        One entry per usable view; at least ``min_views``, spread over the image and tilted.
    image_size : (width, height)
        Image size, px.
    distortion_model : str
        ``'plumb_bob'`` (k1 k2 p1 p2 k3), ``'rational_polynomial'`` (k1 k2 p1 p2 k3 k4 k5 k6) or
        ``'equidistant'`` (fisheye k1..k4).
    radial_coefficients : int or None
        How many radial coefficients to estimate; the rest are fixed to 0.  Default: 2 for plumb_bob
        (like ROS ``camera_calibration``: k3 is poorly determined on ordinary lenses), 6 for
        rational_polynomial, 4 for equidistant.
    fix_principal_point, fix_aspect_ratio, zero_tangential : bool
        OpenCV's ``CALIB_FIX_PRINCIPAL_POINT``, ``CALIB_FIX_ASPECT_RATIO``, ``CALIB_ZERO_TANGENT_DIST``.
    outlier_factor : float or None
        Views whose RMS error exceeds this factor times the median are dropped and the calibration
        repeated once (a mis-detected board would otherwise bias everything).  ``None`` keeps all.
    min_views : int
        Fewer usable views raise :class:`CalibrationError`.

    Returns
    -------
    IntrinsicCalibration

    """
    if distortion_model not in DISTORTION_MODELS:
        raise CalibrationError(f'distortion model {distortion_model!r} unknown; '
                               f'use one of {DISTORTION_MODELS}')
    dets = [d for d in detections if d is not None and len(d.image_points) >= 6]
    if len(dets) < min_views:
        raise CalibrationError(f'need at least {min_views} board views with >= 6 corners, got {len(dets)}')
    width, height = int(image_size[0]), int(image_size[1])
    result = _calibrate_once(dets, (width, height), distortion_model, radial_coefficients,
                             fix_principal_point, fix_aspect_ratio, zero_tangential)
    rejected = []
    if outlier_factor is not None and len(dets) > min_views:
        errs = result.per_view_rms_px
        bad = errs > outlier_factor * max(np.median(errs), 1e-3)
        if np.any(bad) and np.count_nonzero(~bad) >= min_views:
            rejected = [d.label for d, b in zip(dets, bad) if b]
            dets = [d for d, b in zip(dets, bad) if not b]
            result = _calibrate_once(dets, (width, height), distortion_model, radial_coefficients,
                                     fix_principal_point, fix_aspect_ratio, zero_tangential)
    result.rejected = rejected
    return result


def _calibrate_once(dets, size, model, n_radial, fix_pp, fix_aspect, zero_tangential):
    obj = [d.object_points.astype(np.float32).reshape(-1, 1, 3) for d in dets]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets]
    width, height = size
    f0 = 0.5 * width / math.tan(math.radians(45.0))  # fisheye start: a 90 deg lens
    K0 = np.array([[f0, 0, (width - 1) / 2.0], [0, f0, (height - 1) / 2.0], [0, 0, 1]])
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    std = {}
    if model == 'equidistant':
        n_radial = 4 if n_radial is None else int(n_radial)
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        for k in range(n_radial + 1, 5):
            flags |= getattr(cv2.fisheye, f'CALIB_FIX_K{k}')
        if fix_pp:
            flags |= cv2.fisheye.CALIB_FIX_PRINCIPAL_POINT
        obj64 = [o.astype(np.float64) for o in obj]
        img64 = [i.astype(np.float64) for i in img]
        # fisheye.calibrate needs a reasonable start; the pinhole guess is one
        flags |= cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(obj64, img64, size, K0.copy(), np.zeros((4, 1)),
                                                        flags=flags, criteria=criteria)
        D = np.asarray(D, dtype=np.float64).reshape(-1)[:4]
    else:
        flags = 0
        if model == 'rational_polynomial':
            flags |= cv2.CALIB_RATIONAL_MODEL
            n_radial = 6 if n_radial is None else int(n_radial)
        else:
            n_radial = 2 if n_radial is None else int(n_radial)
            if n_radial > 3:
                raise CalibrationError('plumb_bob has at most 3 radial coefficients')
        for k in range(n_radial + 1, 7):
            flags |= getattr(cv2, f'CALIB_FIX_K{k}')
        if fix_pp:
            flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
        if fix_aspect:
            flags |= cv2.CALIB_FIX_ASPECT_RATIO
        if zero_tangential:
            flags |= cv2.CALIB_ZERO_TANGENT_DIST
        # no CALIB_USE_INTRINSIC_GUESS: OpenCV initializes from the board homographies (K0 gives fx/fy = 1)
        out = cv2.calibrateCameraExtended(obj, img, size, K0.copy(), None, flags=flags, criteria=criteria)
        rms, K, D, rvecs, tvecs, std_int = out[:6]
        n_d = 8 if model == 'rational_polynomial' else 5
        D = np.asarray(D, dtype=np.float64).reshape(-1)[:n_d]
        s = np.asarray(std_int, dtype=np.float64).reshape(-1)
        if s.size >= 4:
            std = {'fx': float(s[0]), 'fy': float(s[1]), 'cx': float(s[2]), 'cy': float(s[3])}
    K = np.asarray(K, dtype=np.float64)
    camera = CameraModel(width, height, K, D, model)
    per_view, sq_sum, n_sum, poses = [], 0.0, 0, []
    for d, rv, tv in zip(dets, rvecs, tvecs):
        rv = np.asarray(rv, dtype=np.float64).reshape(3)
        tv = np.asarray(tv, dtype=np.float64).reshape(3)
        R, _ = cv2.Rodrigues(rv)
        proj = camera.project(d.object_points @ R.T + tv)
        e2 = np.sum((proj - d.image_points) ** 2, axis=1)
        per_view.append(math.sqrt(float(np.mean(e2))))
        sq_sum += float(np.sum(e2))
        n_sum += e2.size
        poses.append((rv, tv))
    return IntrinsicCalibration(camera=camera, rms_px=math.sqrt(sq_sum / n_sum),
                                per_view_rms_px=np.asarray(per_view), labels=[d.label for d in dets],
                                intrinsic_std=std, board_poses=poses)
