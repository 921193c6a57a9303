# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Camera calibration: board intrinsics, the paper's fiducial focal-length refinement, corner noise.

Three steps, in the order a user runs them (section III.A of the paper):

1. :func:`calibrate_intrinsics` -- intrinsics and lens distortion from views of a chessboard or ChArUco
   board (:class:`BoardSpec`, :func:`detect_board`), with the RMS reprojection error in pixels.
2. :func:`refine_focal_length` -- the paper's refinement: from images of fiducials at known separations
   adjust the focal length (and optionally the *effective* marker size that segmentation produces) by least
   squares so that measured inter-fiducial distances match the true ones.  This absorbs what the board
   calibration cannot see: the fiducial detector's own boundary bias.
3. :class:`CornerNoiseModel` / :func:`fit_corner_noise_model` -- the corner standard deviation (px) that
   :func:`dynarray_ros.marker_pose.estimate_marker_pose` takes, as a function of the marker's size in
   pixels, fitted on images with known true corners (renders) so the pose covariance is honest.

Everything here is ROS-free: numpy arrays in, dataclasses out.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
from scipy.optimize import least_squares

from dynarray_ros.camera_model import CameraModel

DISTORTION_MODELS = ('plumb_bob', 'rational_polynomial', 'equidistant')
BOARD_KINDS = ('chessboard', 'charuco')
CHARUCO_WINDOW_FRACTION = 0.12


class CalibrationError(ValueError):
    """Raised when calibration input is unusable; the message names the problem."""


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
    if not hasattr(cv2.aruco, name):
        raise CalibrationError(f'unknown OpenCV aruco dictionary {name!r} '
                               '(e.g. DICT_4X4_50, DICT_APRILTAG_36h11)')
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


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


def _refine_saddles(gray, pts, nx, window_fraction=0.3):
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
    half = int(np.clip(window_fraction * spacing, 2, 10))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    out = cv2.cornerSubPix(gray, pts.reshape(-1, 1, 2).copy(), (half, half), (-1, -1), criteria)
    out = out.reshape(-1, 2).astype(np.float64)
    moved = np.linalg.norm(out - pts, axis=1)
    # a refinement that wandered off (clutter, a neighbouring corner) keeps the detector's position
    return np.where((moved < 0.25 * spacing)[:, None], out, pts.astype(np.float64))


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
    # the markers inside the white squares come within 1/8 square of a corner: a smaller window
    pts = _refine_saddles(gray, ch_corners, board.inner_corners[0], CHARUCO_WINDOW_FRACTION)
    # ChArUco corner i is inner corner i in OpenCV's row-major order, origin at the board's top-left
    obj_all = board.object_points()
    return BoardDetection(pts, obj_all[ids], ids, label)


# ---------------------------------------------------------------------------------------- intrinsics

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


# ------------------------------------------------------------------ fiducial focal-length refinement

@dataclass
class FiducialPairView:
    """
    One image of fiducials whose pairwise true distances are known.

    Attributes
    ----------
    corners : dict[int, ndarray (4, 2)]
        Detected corners of each marker id, px, OpenCV order.
    pairs : list of (id_a, id_b, distance)
        Marker-centre separations, m.
    label : str
        Image name for reports.

    """

    corners: Dict[int, np.ndarray]
    pairs: List[Tuple[int, int, float]]
    label: str = ''


@dataclass
class FocalRefinement:
    """
    Result of :func:`refine_focal_length`.

    Attributes
    ----------
    camera : CameraModel
        The camera with ``fx, fy`` scaled by ``focal_scale`` (principal point and distortion unchanged).
    marker_size : float
        The effective marker side to configure, m (the input size unless ``fit_marker_size``).
    edge_offset_px : float
        Outward corner correction to apply to detections (:func:`offset_quad`), px (0 unless fitted).
    focal_scale, size_scale : float
        Fitted multipliers (1 = no change).
    focal_scale_std, size_scale_std, edge_offset_std_px : float
        One-sigma uncertainties from the least-squares Jacobian (0 for parameters not fitted).
    errors_before, errors_after : ndarray, shape (n_pairs,)
        Measured minus true distance of every used pair, m, before and after.
    labels : list of str
        ``'image:id_a-id_b'`` of each pair.
    n_missing : int
        Pairs skipped because a marker was not detected or its pose failed.

    """

    camera: CameraModel
    marker_size: float
    edge_offset_px: float
    focal_scale: float
    size_scale: float
    focal_scale_std: float
    size_scale_std: float
    edge_offset_std_px: float
    errors_before: np.ndarray
    errors_after: np.ndarray
    labels: List[str]
    n_missing: int = 0

    def summary(self) -> str:
        """Human-readable before/after report (mean absolute, RMS and max error in cm)."""
        def stats(e):
            a = np.abs(e) * 100.0
            return (f'mean |e| {a.mean():.3f} cm, RMS {np.sqrt(np.mean(a ** 2)):.3f} cm, '
                    f'max {a.max():.3f} cm, mean e {np.mean(e) * 100:+.3f} cm')
        K = self.camera.K
        return (f'{len(self.labels)} pairs ({self.n_missing} skipped)\n'
                f'before: {stats(self.errors_before)}\n'
                f'after:  {stats(self.errors_after)}\n'
                f'focal scale {self.focal_scale:.5f} +- {self.focal_scale_std:.5f} -> fx {K[0, 0]:.3f} px, '
                f'fy {K[1, 1]:.3f} px\n'
                f'marker size scale {self.size_scale:.5f} +- {self.size_scale_std:.5f} -> '
                f'{self.marker_size:.5f} m\n'
                f'edge offset {self.edge_offset_px:+.4f} +- {self.edge_offset_std_px:.4f} px')


def scaled_camera(camera: CameraModel, focal_scale: float) -> CameraModel:
    """Copy of ``camera`` with ``fx`` and ``fy`` multiplied by ``focal_scale`` (dimensionless)."""
    K = np.array(camera.K, dtype=np.float64, copy=True)
    K[0, 0] *= focal_scale
    K[1, 1] *= focal_scale
    K[0, 1] *= focal_scale
    return CameraModel(camera.width, camera.height, K, np.array(camera.D, dtype=np.float64),
                       camera.distortion_model, getattr(camera, 'frame_id', ''))


def offset_quad(corners: np.ndarray, delta_px: float) -> np.ndarray:
    """
    Move every side of a quadrilateral outward by ``delta_px`` along its normal (negative: inward).

    This is the correction of a segmentation boundary that sits ``-delta_px`` inside the true edge (the
    paper's threshold effect: a gamma-encoded, blurred edge crosses half-way between black and white on the
    dark side of the physical edge).

    Parameters
    ----------
    corners : ndarray, shape (4, 2)
        Quadrilateral corners in order (either direction), px.
    delta_px : float
        Outward shift of every side, px.

    Returns
    -------
    ndarray, shape (4, 2)
        Intersections of the shifted sides, px.

    """
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    if delta_px == 0.0:
        return c.copy()
    centre = c.mean(axis=0)
    lines = []
    for i in range(4):
        p, q = c[i], c[(i + 1) % 4]
        d = q - p
        n = np.array([d[1], -d[0]]) / max(np.hypot(d[0], d[1]), 1e-12)
        if np.dot(n, p - centre) < 0:
            n = -n
        lines.append((n, float(np.dot(n, p)) + delta_px))  # side: n . x = offset
    out = np.empty_like(c)
    for k in range(4):
        (n1, o1), (n2, o2) = lines[k - 1], lines[k]
        A = np.array([n1, n2])
        if abs(np.linalg.det(A)) < 1e-9:
            out[k] = c[k]
        else:
            out[k] = np.linalg.solve(A, [o1, o2])
    return out


def _fast_centre(corners_px, camera, marker_size):
    """Marker centre (3,) m by OpenCV's IPPE_SQUARE on undistorted corners (the lower-error solution)."""
    xn = camera.undistort_points(np.asarray(corners_px, dtype=np.float64).reshape(4, 2))
    h = 0.5 * marker_size
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, xn.reshape(4, 1, 2), np.eye(3), None,
                                                flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not n:
        return None
    k = int(np.argmin(np.asarray(errs).reshape(-1))) if errs is not None and len(errs) else 0
    return np.asarray(tvecs[k], dtype=np.float64).reshape(3)


def marker_centres(corners: Dict[int, np.ndarray], camera: CameraModel, marker_size: float,
                   ids: Optional[Sequence[int]] = None, edge_offset_px: float = 0.0,
                   fast: bool = False) -> Dict[int, np.ndarray]:
    """
    Marker-centre positions in the camera optical frame, m, from detected corners.

    Parameters
    ----------
    corners : dict[int, ndarray (4, 2)]
        Detected corners per marker id, px.
    camera : CameraModel
        Intrinsics and distortion.
    marker_size : float
        Side of the black square, m.
    ids : sequence of int or None
        Only these ids (default all).
    edge_offset_px : float
        Outward side correction applied first (:func:`offset_quad`), px.
    fast : bool
        Use OpenCV's IPPE_SQUARE on undistorted corners (about 50x faster, used inside the least-squares
        loop) instead of :func:`dynarray_ros.marker_pose.estimate_marker_pose` (what the localizer runs).

    Returns
    -------
    dict[int, ndarray (3,)]
        Ids whose pose estimation failed are left out.

    """
    from dynarray_ros.marker_pose import estimate_marker_pose
    out = {}
    for mid in (corners.keys() if ids is None else ids):
        if mid not in corners:
            continue
        try:
            c = offset_quad(corners[mid], edge_offset_px)
            if fast:
                centre = _fast_centre(c, camera, marker_size)
            else:
                pose = estimate_marker_pose(c, marker_size, camera, 0.1)
                centre = None if pose is None else pose.translation
        except (ValueError, np.linalg.LinAlgError, cv2.error):
            continue
        if centre is None or not np.all(np.isfinite(centre)):
            continue
        out[mid] = np.asarray(centre, dtype=np.float64).reshape(3)
    return out


def pair_distance_errors(views: Sequence[FiducialPairView], camera: CameraModel, marker_size: float,
                         edge_offset_px: float = 0.0,
                         fast: bool = False) -> Tuple[np.ndarray, List[str], int]:
    """
    Measured minus true inter-fiducial distance of every pair, m (corners corrected by ``edge_offset_px``).

    ``fast`` selects the pose solver as in :func:`marker_centres`.

    Returns
    -------
    errors : ndarray, shape (n,)
    labels : list of str
    n_missing : int
        Pairs with an undetected marker.

    """
    errors, labels, missing = [], [], 0
    for v in views:
        ids = sorted({int(a) for a, _, _ in v.pairs} | {int(b) for _, b, _ in v.pairs})
        centres = marker_centres(v.corners, camera, marker_size, ids, edge_offset_px, fast)
        for a, b, d in v.pairs:
            if int(a) not in centres or int(b) not in centres:
                missing += 1
                continue
            errors.append(float(np.linalg.norm(centres[int(a)] - centres[int(b)])) - float(d))
            labels.append(f'{v.label}:{a}-{b}')
    return np.asarray(errors, dtype=np.float64), labels, missing


class _FastPairErrors:
    """Pair errors for the least-squares loop: one batched undistortion, OpenCV IPPE_SQUARE per marker."""

    def __init__(self, views, labels):
        keep = set(labels)
        self.quads, index = [], {}
        self.pairs = []
        for v in views:
            for a, b, d in v.pairs:
                if f'{v.label}:{a}-{b}' not in keep:
                    continue
                for m in (int(a), int(b)):
                    if (v.label, m) not in index:
                        index[(v.label, m)] = len(self.quads)
                        self.quads.append(np.asarray(v.corners[m], dtype=np.float64).reshape(4, 2))
                self.pairs.append((index[(v.label, int(a))], index[(v.label, int(b))], float(d)))
        self.pairs = np.array(self.pairs, dtype=np.float64).reshape(-1, 3)

    def __call__(self, camera, marker_size, delta):
        quads = np.concatenate([offset_quad(q, delta) for q in self.quads]) if delta else \
            np.concatenate(self.quads)
        xn = camera.undistort_points(quads).reshape(-1, 4, 2)
        h = 0.5 * marker_size
        obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        centres = np.full((len(self.quads), 3), np.nan)
        for i, q in enumerate(xn):
            try:
                n, _, tvecs, errs = cv2.solvePnPGeneric(obj, q.reshape(4, 1, 2), np.eye(3), None,
                                                        flags=cv2.SOLVEPNP_IPPE_SQUARE)
            except cv2.error:
                continue
            if n:
                k = int(np.argmin(np.asarray(errs).reshape(-1))) if errs is not None and len(errs) else 0
                centres[i] = np.asarray(tvecs[k]).reshape(3)
        ia, ib = self.pairs[:, 0].astype(int), self.pairs[:, 1].astype(int)
        e = np.linalg.norm(centres[ia] - centres[ib], axis=1) - self.pairs[:, 2]
        return np.where(np.isfinite(e), e, 1.0)


def refine_focal_length(views: Sequence[FiducialPairView], camera: CameraModel, marker_size: float,
                        fit_marker_size: bool = False, fit_edge_offset: bool = False,
                        edge_offset_px: float = 0.0, focal_prior_std: Optional[float] = None,
                        max_scale_change: float = 0.2, max_edge_offset_px: float = 2.0) -> FocalRefinement:
    """
    Refine the focal length from fiducials at known separations (the paper's method, least squares).

    Minimizes the sum over pairs of (measured - true distance)^2, m^2, over a focal multiplier ``s_f``
    (``fx, fy <- s_f fx, s_f fy``) and optionally a marker-size multiplier ``s_m`` and an edge offset
    ``delta`` (px, every detected side moved outward by ``delta`` before the pose, :func:`offset_quad`).

    What each parameter can absorb: for a fronto-parallel marker at depth z the depth scales with
    ``s_f s_m`` and the lateral position with ``s_m``, so the size is only identifiable when the pairs
    include sideways separations as well as separations in depth.  A segmentation boundary that sits a
    fixed number of pixels inside the true edge (the paper's threshold effect) shrinks small, far markers
    relatively more; only ``delta`` models that, and it is identifiable when the markers span a range of
    distances.  The reported standard deviations show whether the data determined each parameter.

    Parameters
    ----------
    views : sequence of FiducialPairView
        Images of fiducials at known separations (several frames of a still scene may be given).
    camera : CameraModel
        The board calibration.
    marker_size : float
        Nominal marker side, m.
    fit_marker_size : bool
        Also fit the effective marker size.
    fit_edge_offset : bool
        Also fit the edge offset ``delta``, px.
    edge_offset_px : float
        Start (or fixed, when not fitted) value of ``delta``, px.
    focal_prior_std : float or None
        Relative one-sigma uncertainty of the given focal length (e.g. the board calibration's
        ``intrinsic_std['fx'] / fx``).  When given, ``(s_f - 1) / focal_prior_std`` joins the residuals,
        weighted by the pair-error scatter of a first unconstrained fit, so a well-determined board
        focal length is only moved as far as the fiducial data really require.  ``None``: the paper's
        method, the fiducials alone decide.
    max_scale_change : float
        Bound on ``|s - 1|`` of both multipliers.
    max_edge_offset_px : float
        Bound on ``|delta|``, px.

    Returns
    -------
    FocalRefinement

    """
    if not marker_size > 0:
        raise CalibrationError(f'marker_size must be > 0 m, got {marker_size}')
    before, labels, missing = pair_distance_errors(views, camera, marker_size, edge_offset_px)
    # the least-squares loop uses the fast solver on the pairs the full one could measure
    _, fast_labels, _ = pair_distance_errors(views, camera, marker_size, edge_offset_px, True)
    if fast_labels != labels:
        keep = set(labels) & set(fast_labels)
        views = [FiducialPairView(v.corners, [p for p in v.pairs if f'{v.label}:{p[0]}-{p[1]}' in keep],
                                  v.label) for v in views]
        dropped = len(labels) - len(keep)
        before, labels, missing = pair_distance_errors(views, camera, marker_size, edge_offset_px)
        missing += dropped
    names = ['focal'] + (['size'] if fit_marker_size else []) + (['edge'] if fit_edge_offset else [])
    n_params = len(names)
    if before.size < n_params:
        raise CalibrationError(f'{before.size} usable fiducial pairs; need at least {n_params} '
                               f'({missing} pairs had an undetected marker)')

    def unpack(p):
        v = dict(zip(names, p))
        return v['focal'], v.get('size', 1.0), v.get('edge', edge_offset_px)

    prior_weight = [0.0]

    fast = _FastPairErrors(views, labels)

    def residuals(p):
        s_f, s_m, delta = unpack(p)
        e = fast(scaled_camera(camera, s_f), marker_size * s_m, delta)
        if focal_prior_std is not None:
            e = np.append(e, prior_weight[0] * (s_f - 1.0))
        return e

    x0 = np.array([{'focal': 1.0, 'size': 1.0, 'edge': edge_offset_px}[n] for n in names])
    lo = np.array([1.0 - max_scale_change if n != 'edge' else -max_edge_offset_px for n in names])
    hi = np.array([1.0 + max_scale_change if n != 'edge' else max_edge_offset_px for n in names])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    scale = np.array([1e-2 if n != 'edge' else 0.1 for n in names])
    sol = least_squares(residuals, x0, bounds=(lo, hi), diff_step=1e-5, x_scale=scale,
                        xtol=1e-12, ftol=1e-12)
    dof = max(before.size - n_params, 1)
    sigma2 = float(np.sum(sol.fun[:before.size] ** 2)) / dof
    if focal_prior_std is not None:
        if not focal_prior_std > 0:
            raise CalibrationError(f'focal_prior_std must be > 0, got {focal_prior_std}')
        # chi^2 = sum (e / sigma_e)^2 + ((s_f - 1) / prior)^2, scaled by sigma_e^2 to stay in metres
        prior_weight[0] = math.sqrt(sigma2) / float(focal_prior_std)
        sol = least_squares(residuals, sol.x, bounds=(lo, hi), diff_step=1e-5, x_scale=scale,
                            xtol=1e-12, ftol=1e-12)
    try:
        stds = np.sqrt(np.clip(np.diag(np.linalg.inv(sol.jac.T @ sol.jac) * sigma2), 0, None))
    except np.linalg.LinAlgError:
        stds = np.full(n_params, np.inf)
    std = dict(zip(names, stds))
    s_f, s_m, delta = unpack(sol.x)
    refined = scaled_camera(camera, s_f)
    after, _, _ = pair_distance_errors(views, refined, marker_size * s_m, delta)
    return FocalRefinement(camera=refined, marker_size=marker_size * s_m, edge_offset_px=float(delta),
                           focal_scale=float(s_f), size_scale=float(s_m),
                           focal_scale_std=float(std['focal']), size_scale_std=float(std.get('size', 0.0)),
                           edge_offset_std_px=float(std.get('edge', 0.0)),
                           errors_before=before, errors_after=after, labels=labels, n_missing=missing)


def parse_pair_file(data: dict) -> Tuple[Dict[str, List[Tuple[int, int, float]]], dict]:
    """
    Parse the fiducial-pair description (YAML already loaded into a dict).

    Format::

        marker_size: 0.12            # optional, m
        dictionary: DICT_4X4_50      # optional
        images:
          pairs_000.png: [[7, 8, 0.500], [7, 9, 1.000]]     # id_a, id_b, true centre distance (m)
          pairs_001.png:
            - {a: 7, b: 8, distance: 0.75}

    Returns
    -------
    pairs : dict[image name -> list of (id_a, id_b, distance)]
    options : dict
        The other top-level keys (``marker_size``, ``dictionary``).

    """
    if not isinstance(data, dict) or 'images' not in data:
        raise CalibrationError("fiducial pair file needs a top-level 'images' mapping")
    images = data['images']
    if not isinstance(images, dict) or not images:
        raise CalibrationError("'images' must map image file names to lists of [id_a, id_b, distance]")
    out = {}
    for name, entries in images.items():
        if not isinstance(entries, list) or not entries:
            raise CalibrationError(f'images.{name}: expected a non-empty list of pairs')
        pairs = []
        for i, e in enumerate(entries):
            try:
                if isinstance(e, dict):
                    a, b, d = int(e['a']), int(e['b']), float(e['distance'])
                else:
                    a, b, d = int(e[0]), int(e[1]), float(e[2])
            except (KeyError, IndexError, TypeError, ValueError):
                raise CalibrationError(f'images.{name}[{i}]: expected [id_a, id_b, distance_m], got {e!r}')
            if a == b or not d > 0:
                raise CalibrationError(f'images.{name}[{i}]: ids must differ and distance must be > 0 m')
            pairs.append((a, b, d))
        out[str(name)] = pairs
    options = {k: v for k, v in data.items() if k != 'images'}
    return out, options


# ------------------------------------------------------------------------------------- camera response

def gamma_linearization_lut(gamma: float) -> np.ndarray:
    """
    Lookup table, shape (256,) uint8, mapping gamma-encoded grey levels to linear light (x 255).

    Edge-based corner refinement puts the edge where the intensity is half-way between black and white;
    on a gamma-encoded image (output = linear ** (1 / gamma)) that point lies on the dark side of the
    physical edge, by about 0.45 blur sigmas for gamma 2.2, so squares are measured too small and far
    markers too far (the paper's segmentation-threshold effect).  Apply the table before detection
    (``lut[gray]``); ``gamma = 1`` is the identity.
    """
    if not gamma > 0:
        raise CalibrationError(f'gamma must be > 0, got {gamma}')
    x = np.arange(256, dtype=np.float64) / 255.0
    return np.clip(np.rint(255.0 * x ** float(gamma)), 0, 255).astype(np.uint8)


def linearize_gray(gray: np.ndarray, gamma: float) -> np.ndarray:
    """Undo the encoding gamma of a uint8 image of shape (h, w) (see :func:`gamma_linearization_lut`)."""
    gray = np.asarray(gray)
    if gray.dtype != np.uint8:
        raise CalibrationError(f'linearize_gray needs a uint8 image, got {gray.dtype}')
    if gamma == 1.0:
        return gray
    return gamma_linearization_lut(gamma)[gray]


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


# -------------------------------------------------------------------------------- corner noise model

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


def quad_side_px(corners: np.ndarray) -> float:
    """Mean side length of a quadrilateral ``(4, 2)`` px, px."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))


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
