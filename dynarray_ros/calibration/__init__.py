# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Camera calibration, in the order a user runs the steps (section III.A of the paper).

1. :mod:`.board` and :mod:`.intrinsics` -- intrinsics and lens distortion from views of a chessboard or
   ChArUco board, with the RMS reprojection error in pixels.
2. :mod:`.focal_refinement` -- the paper's refinement of the focal length from fiducials at known
   separations.
3. :mod:`.corner_noise` -- the corner standard deviation (px) behind the pose covariance, fitted on
   images with known true corners.

Calibration uses vision (the camera model, the marker pose); vision never imports calibration.
"""


class CalibrationError(ValueError):
    """Raised when calibration input is unusable; the message names the problem."""
