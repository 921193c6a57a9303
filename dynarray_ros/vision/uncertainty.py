# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Uncertainty of a marker-based position.

Corner noise as a function of the marker size in pixels, and what uncertain intrinsics add to the
position covariance that ``marker_pose`` propagates from the corners.
"""

from dataclasses import dataclass
import math

import numpy as np

from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.marker_quad import quad_side_px


def intrinsics_point_covariance(point_cam: np.ndarray, camera: CameraModel, focal_rel_std: float,
                                cx_std_px: float, cy_std_px: float) -> np.ndarray:
    """
    Position covariance (3, 3), m^2, that uncertain intrinsics add to a marker-based point.

    The corner-noise covariance of ``marker_pose`` takes the camera as exact.  For a marker seen at
    fixed pixels, a principal-point error ``d cx`` moves the point sideways by ``-z d cx / fx`` and a
    relative focal error ``e`` moves it in depth by ``z e`` (depth from apparent size scales with f, the
    lateral position does not).  Add this to ``marker_pose.point_covariance`` for positions in the
    camera frame.

    Parameters
    ----------
    point_cam : ndarray, shape (3,)
        The point in the camera optical frame, m.
    camera : CameraModel
        The calibrated camera (for fx, fy in px).
    focal_rel_std : float
        One-sigma relative focal-length uncertainty (e.g. ``FocalRefinement.focal_scale_std``).
    cx_std_px, cy_std_px : float
        One-sigma principal-point uncertainty, px (``IntrinsicCalibration.intrinsic_std``).

    Returns
    -------
    ndarray, shape (3, 3)

    """
    z = float(np.asarray(point_cam, dtype=np.float64).reshape(3)[2])
    J = np.diag([-z / camera.K[0, 0], -z / camera.K[1, 1], z])
    return J @ np.diag([cx_std_px ** 2, cy_std_px ** 2, focal_rel_std ** 2]) @ J.T


@dataclass
class CornerNoiseModel:
    """
    Standard deviation of a detected marker corner, px, as a function of the marker's pixel size.

    ``sigma(L) = sqrt(floor_px^2 + (scale_px * reference_px / L)^2)`` where ``L`` is the mean side of
    the detected quadrilateral in px: small (far or oblique) markers have fewer edge pixels to fit, so
    their corners scatter more; ``floor_px`` is what remains on large markers (noise, blur bias).
    """

    floor_px: float = 0.05
    scale_px: float = 0.05
    reference_px: float = 40.0

    def sigma(self, corners: np.ndarray) -> float:
        """Corner sigma, px, for detected corners of shape ``(4, 2)`` px."""
        L = max(quad_side_px(corners), 1.0)
        return float(math.hypot(self.floor_px, self.scale_px * self.reference_px / L))
