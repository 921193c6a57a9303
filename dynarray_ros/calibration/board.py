# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Calibration boards: a chessboard or ChArUco target and its detection in a grey image."""

from dataclasses import dataclass
from typing import Optional, Tuple

import cv2
import numpy as np

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.vision.dictionaries import get_dictionary

BOARD_KINDS = ('chessboard', 'charuco')
# sub-pixel window of ChArUco corners, fraction of the corner spacing: the markers inside the white
# squares come within 1/8 square of a corner
CHARUCO_WINDOW_FRACTION = 0.12
# sub-pixel window of chessboard corners, fraction of the corner spacing, and its half-size bounds, px
SADDLE_WINDOW_FRACTION = 0.3
SADDLE_HALF_WINDOW_PX = (2, 10)
# a refined corner that moved more than this fraction of the spacing wandered off (clutter, a neighbour)
MAX_SADDLE_MOVE = 0.25


# --------------------------------------------------------------------------------------------- boards

@dataclass
class BoardSpec:
    """
    A planar calibration target.

    Attributes
    ----------
    kind : str
        ``'chessboard'`` or ``'charuco'``.
    columns, rows : int
        Number of *squares* across and down (a chessboard has ``(columns-1) x (rows-1)`` inner corners;
        the ROS ``cameracalibrator --size`` option counts inner corners instead).
    square_size : float
        Side of one square, m.
    marker_size : float or None
        ChArUco only: side of the ArUco markers inside the white squares, m.
    dictionary : str
        ChArUco only: OpenCV predefined dictionary name of the markers.
    legacy_pattern : bool
        ChArUco only: boards made by OpenCV < 4.6 with an even number of rows start with a white square.

    """

    kind: str
    columns: int
    rows: int
    square_size: float
    marker_size: Optional[float] = None
    dictionary: str = 'DICT_4X4_50'
    legacy_pattern: bool = False

    def __post_init__(self):
        if self.kind not in BOARD_KINDS:
            raise CalibrationError(f'board kind {self.kind!r} unknown; use one of {BOARD_KINDS}')
        if int(self.columns) < 3 or int(self.rows) < 3:
            raise CalibrationError(f'board needs at least 3x3 squares, got {self.columns}x{self.rows}')
        if not self.square_size > 0:
            raise CalibrationError(f'square_size must be > 0 m, got {self.square_size}')
        if self.kind == 'charuco':
            if self.marker_size is None or not 0 < self.marker_size < self.square_size:
                raise CalibrationError('a ChArUco board needs 0 < marker_size < square_size '
                                       f'(got marker_size={self.marker_size}, '
                                       f'square_size={self.square_size})')
        self.columns, self.rows = int(self.columns), int(self.rows)

    @property
    def inner_corners(self) -> Tuple[int, int]:
        """Inner corner grid ``(across, down)``."""
        return self.columns - 1, self.rows - 1

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, shape ``(n, 3)``, m, row-major from the top-left, z = 0."""
        nx, ny = self.inner_corners
        gx, gy = np.meshgrid(np.arange(1, nx + 1), np.arange(1, ny + 1))
        pts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1) * self.square_size
        return pts.astype(np.float64)

    def charuco_board(self):
        """Build the OpenCV ``CharucoBoard`` of this spec (ChArUco only)."""
        dictionary = _aruco_dictionary(self.dictionary)
        board = cv2.aruco.CharucoBoard((self.columns, self.rows), float(self.square_size),
                                       float(self.marker_size), dictionary)
        if self.legacy_pattern and hasattr(board, 'setLegacyPattern'):
            board.setLegacyPattern(True)
        return board


def _aruco_dictionary(name: str):
    """Return the predefined dictionary ``name``; CalibrationError naming the valid ones if none."""
    try:
        return get_dictionary(name)
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


@dataclass
class BoardDetection:
    """
    Board corners found in one image.

    Attributes
    ----------
    image_points : ndarray, shape (k, 2)
        Corner pixel coordinates (x right, y down, pixel centres at integers).
    object_points : ndarray, shape (k, 3)
        The same corners in the board frame, m.
    corner_ids : ndarray, shape (k,)
        Row-major inner-corner index of each point (ChArUco may see only part of the board).
    label : str
        Where the image came from (file name), for reports.

    """

    image_points: np.ndarray
    object_points: np.ndarray
    corner_ids: np.ndarray
    label: str = ''


def _to_gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8:
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        else:
            image = np.clip(image, 0, 255).astype(np.uint8)
    return image


def detect_board(image: np.ndarray, board: BoardSpec, label: str = '',
                 min_corners: int = 6) -> Optional[BoardDetection]:
    """
    Find the board's inner corners in one image with sub-pixel accuracy.

    Parameters
    ----------
    image : ndarray, shape (h, w) or (h, w, 3) BGR
        The image.
    board : BoardSpec
        The target.
    label : str
        Stored in the result.
    min_corners : int
        ChArUco views with fewer interpolated corners are rejected.

    Returns
    -------
    BoardDetection or None
        ``None`` when the board is not (completely, for a chessboard) visible.

    """
    gray = _to_gray(image)
    if board.kind == 'chessboard':
        return _detect_chessboard(gray, board, label)
    return _detect_charuco(gray, board, label, min_corners)


def _refine_saddles(gray, pts, nx, window_fraction=SADDLE_WINDOW_FRACTION):
    """
    Refine saddle corners sub-pixel with a window matched to the corner spacing.

    Measured on renders: a 15 px window halves the error of findChessboardCornersSB's own refinement on
    blurred Bayer images (0.03 vs 0.08 px RMS).
    """
    pts = np.asarray(pts, dtype=np.float32).reshape(-1, 2)
    if len(pts) < 2:
        return pts.astype(np.float64)
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    spacing = float(np.median(d.min(axis=1)))
    half = int(np.clip(window_fraction * spacing, *SADDLE_HALF_WINDOW_PX))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    out = cv2.cornerSubPix(gray, pts.reshape(-1, 1, 2).copy(), (half, half), (-1, -1), criteria)
    out = out.reshape(-1, 2).astype(np.float64)
    moved = np.linalg.norm(out - pts, axis=1)
    # a refinement that wandered off keeps the detector's position
    return np.where((moved < MAX_SADDLE_MOVE * spacing)[:, None], out, pts.astype(np.float64))


def _detect_chessboard(gray, board, label):
    size = board.inner_corners
    corners = None
    if hasattr(cv2, 'findChessboardCornersSB'):
        # the sector-based detector finds boards robustly (blur, light gradients)
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
        found, corners = cv2.findChessboardCornersSB(gray, size, flags=flags)
        if not found:
            corners = None
    if corners is None:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, size, flags=flags)
        if not found:
            return None
    pts = _refine_saddles(gray, corners, size[0])
    ids = np.arange(pts.shape[0])
    return BoardDetection(pts, board.object_points(), ids, label)


def _detect_charuco(gray, board, label, min_corners):
    cboard = board.charuco_board()
    if hasattr(cv2.aruco, 'CharucoDetector'):
        detector = cv2.aruco.CharucoDetector(cboard)
        ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
    else:  # OpenCV < 4.7
        dictionary = _aruco_dictionary(board.dictionary)
        m_corners, m_ids, _ = cv2.aruco.detectMarkers(gray, dictionary)
        if m_ids is None or len(m_ids) == 0:
            return None
        _, ch_corners, ch_ids = cv2.aruco.interpolateCornersCharuco(m_corners, m_ids, gray, cboard)
    if ch_ids is None or len(ch_ids) < min_corners:
        return None
    ids = np.asarray(ch_ids).reshape(-1).astype(int)
    pts = _refine_saddles(gray, ch_corners, board.inner_corners[0], CHARUCO_WINDOW_FRACTION)
    # ChArUco corner i is inner corner i in OpenCV's row-major order, origin at the board's top-left
    obj_all = board.object_points()
    return BoardDetection(pts, obj_all[ids], ids, label)
