# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Square fiducial markers (ArUco / AprilTag dictionaries) in a grey image.

The detector wraps OpenCV's ArUco module (4.6 ``detectMarkers`` API through 5.x ``ArucoDetector``) and adds
two things that matter for microphone localization:

* **recall on small tags**: candidate squares that OpenCV segments but fails to decode (typical below about
  20 px side, 2 px per bit) are cut out, upscaled and decoded again;
* **unbiased corners** (refinement ``'edge'``, the default): OpenCV's contour corners lie on the centres of
  the boundary pixels of the thresholded blob, about 0.5 px inside the true black square, so the square is
  measured too small and distances come out short (the effect the dynamic-microphone-array paper describes
  for ARToolKit).  ``'edge'`` fits a line to each side through the points where the intensity profile across
  the edge crosses half-way between the local black and white levels, the physical edge for a symmetric
  blur, and intersects adjacent lines.

Pixel convention: OpenCV's, the centre of the top-left pixel is (0, 0).
"""

from dataclasses import dataclass
import warnings

import cv2
import numpy as np

REFINEMENTS = ('none', 'subpixel', 'contour', 'apriltag', 'edge')
_CV_REFINE = {'none': 'CORNER_REFINE_NONE', 'subpixel': 'CORNER_REFINE_SUBPIX',
              'contour': 'CORNER_REFINE_CONTOUR', 'apriltag': 'CORNER_REFINE_APRILTAG',
              'edge': 'CORNER_REFINE_NONE'}
# OpenCV's CORNER_REFINE_APRILTAG returns corners in the AprilTag library's pixel convention, +0.5 px in x
# and y from every other ArUco method (measured on exact renders: mean error (+0.45, +0.46) px)
APRILTAG_CORNER_OFFSET = -0.5
_CV_REFINE_VALUES = {'CORNER_REFINE_NONE': 0, 'CORNER_REFINE_SUBPIX': 1,
                     'CORNER_REFINE_CONTOUR': 2, 'CORNER_REFINE_APRILTAG': 3}


def dictionary_names():
    """Names of the predefined OpenCV dictionaries this OpenCV build offers, e.g. ``'DICT_4X4_50'``."""
    return sorted(n for n in dir(cv2.aruco)
                  if n.startswith('DICT_') and isinstance(getattr(cv2.aruco, n), int))


def get_dictionary(name):
    """
    Return the OpenCV predefined dictionary called ``name`` (case-insensitive).

    Raises
    ------
    ValueError
        If ``name`` is not a predefined dictionary; the message lists the valid names.

    """
    names = dictionary_names()
    lookup = {n.upper(): n for n in names}
    key = str(name).strip().upper()
    if key not in lookup:
        raise ValueError('unknown fiducial dictionary %r; valid names: %s' % (name, ', '.join(names)))
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, lookup[key]))


@dataclass
class DetectorParams:
    """
    Segmentation, decoding and corner-refinement settings.

    The first group maps one-to-one onto OpenCV's ``DetectorParameters`` (same meaning, snake_case names);
    the defaults differ from OpenCV's where a measurement said so (see docs/fiducials.md).

    Attributes
    ----------
    adaptive_thresh_win_size_min, adaptive_thresh_win_size_max, adaptive_thresh_win_size_step : int
        Adaptive-threshold window sizes tried, in px (odd, >= 3).  Larger windows find larger / blurrier
        tags, smaller windows small tags next to dark clutter.
    adaptive_thresh_constant : float
        Grey levels subtracted from the local mean before thresholding; lower finds low-contrast tags and
        more clutter.
    min_marker_perimeter_rate, max_marker_perimeter_rate : float
        Candidate perimeter limits relative to the larger image side (0.03 on 640 px = 19 px perimeter,
        i.e. 5 px sides).
    polygonal_approx_accuracy_rate : float
        Douglas-Peucker tolerance of the square fit, relative to the perimeter.
    min_corner_distance_rate : float
        Minimum side relative to the perimeter.
    perspective_remove_pixel_per_cell : int
        Resolution of the rectified bit grid used to decode; 8 (OpenCV: 4) decodes small tags better.
    perspective_remove_ignored_margin_per_cell : float
        Fraction of each bit cell ignored at its margin when decoding.
    max_erroneous_bits_in_border_rate, error_correction_rate : float
        Decoding tolerances (OpenCV meaning).  Raising error_correction_rate raises recall and false ids.
    corner_refinement : str
        One of ``REFINEMENTS``: ``'none'``, ``'subpixel'``, ``'contour'``, ``'apriltag'`` (OpenCV's) or
        ``'edge'`` (ours, unbiased, default).
    corner_refinement_win_size : int
        Half window, px, of ``'subpixel'``.
    corner_refinement_max_iterations : int
        Iterations of the OpenCV refinements; ``'edge'`` uses ``min(3, this)`` line fits.
    corner_refinement_min_accuracy : float
        Convergence threshold, px, of the OpenCV refinements.
    upscale_small : bool
        Re-decode small undecoded candidates in an upscaled crop.
    upscale_factor : int
        Upscaling factor of those crops (2..4).
    upscale_max_side_px : float
        Only candidates with a mean side below this (px) are re-decoded.
    detect_inverted_marker : bool
        Also accept white-on-black markers.
    min_edge_contrast : float
        Minimum black/white difference, grey levels, of an edge profile used by ``'edge'``.

    """

    adaptive_thresh_win_size_min: int = 3
    adaptive_thresh_win_size_max: int = 23
    adaptive_thresh_win_size_step: int = 10
    adaptive_thresh_constant: float = 7.0
    min_marker_perimeter_rate: float = 0.03
    max_marker_perimeter_rate: float = 4.0
    polygonal_approx_accuracy_rate: float = 0.03
    min_corner_distance_rate: float = 0.05
    perspective_remove_pixel_per_cell: int = 8
    perspective_remove_ignored_margin_per_cell: float = 0.13
    max_erroneous_bits_in_border_rate: float = 0.35
    error_correction_rate: float = 0.6
    corner_refinement: str = 'edge'
    corner_refinement_win_size: int = 5
    corner_refinement_max_iterations: int = 30
    corner_refinement_min_accuracy: float = 0.1
    upscale_small: bool = True
    upscale_factor: int = 3
    upscale_max_side_px: float = 60.0
    detect_inverted_marker: bool = False
    min_edge_contrast: float = 8.0

    def validate(self):
        """Raise ``ValueError`` naming the first inconsistent setting."""
        if self.corner_refinement not in REFINEMENTS:
            raise ValueError('corner_refinement must be one of %s, got %r'
                             % (', '.join(REFINEMENTS), self.corner_refinement))
        if int(self.adaptive_thresh_win_size_min) < 3:
            raise ValueError('adaptive_thresh_win_size_min must be >= 3 px')
        if int(self.adaptive_thresh_win_size_max) < int(self.adaptive_thresh_win_size_min):
            raise ValueError('adaptive_thresh_win_size_max must be >= adaptive_thresh_win_size_min')
        if int(self.adaptive_thresh_win_size_step) < 1:
            raise ValueError('adaptive_thresh_win_size_step must be >= 1 px')
        if not 0.0 < self.min_marker_perimeter_rate < self.max_marker_perimeter_rate:
            raise ValueError('need 0 < min_marker_perimeter_rate < max_marker_perimeter_rate')
        if self.polygonal_approx_accuracy_rate <= 0:
            raise ValueError('polygonal_approx_accuracy_rate must be > 0')
        if int(self.perspective_remove_pixel_per_cell) < 1:
            raise ValueError('perspective_remove_pixel_per_cell must be >= 1')
        if not 1 <= int(self.upscale_factor) <= 8:
            raise ValueError('upscale_factor must be within 1..8')

    def to_opencv(self, refinement=None):
        """Build OpenCV ``DetectorParameters`` with these settings (``refinement`` overrides the method)."""
        if hasattr(cv2.aruco, 'DetectorParameters_create'):  # OpenCV < 4.7
            p = cv2.aruco.DetectorParameters_create()
        else:
            p = cv2.aruco.DetectorParameters()
        p.adaptiveThreshWinSizeMin = int(self.adaptive_thresh_win_size_min)
        p.adaptiveThreshWinSizeMax = int(self.adaptive_thresh_win_size_max)
        p.adaptiveThreshWinSizeStep = int(self.adaptive_thresh_win_size_step)
        p.adaptiveThreshConstant = float(self.adaptive_thresh_constant)
        p.minMarkerPerimeterRate = float(self.min_marker_perimeter_rate)
        p.maxMarkerPerimeterRate = float(self.max_marker_perimeter_rate)
        p.polygonalApproxAccuracyRate = float(self.polygonal_approx_accuracy_rate)
        p.minCornerDistanceRate = float(self.min_corner_distance_rate)
        p.perspectiveRemovePixelPerCell = int(self.perspective_remove_pixel_per_cell)
        p.perspectiveRemoveIgnoredMarginPerCell = float(self.perspective_remove_ignored_margin_per_cell)
        p.maxErroneousBitsInBorderRate = float(self.max_erroneous_bits_in_border_rate)
        p.errorCorrectionRate = float(self.error_correction_rate)
        method = _CV_REFINE[refinement or self.corner_refinement]
        p.cornerRefinementMethod = int(getattr(cv2.aruco, method, _CV_REFINE_VALUES[method]))
        p.cornerRefinementWinSize = int(self.corner_refinement_win_size)
        p.cornerRefinementMaxIterations = int(self.corner_refinement_max_iterations)
        p.cornerRefinementMinAccuracy = float(self.corner_refinement_min_accuracy)
        p.detectInvertedMarker = bool(self.detect_inverted_marker)
        return p


@dataclass
class Detection:
    """
    One decoded marker.

    Attributes
    ----------
    id : int
        Marker id in the dictionary.
    corners : ndarray, shape (4, 2)
        Outer corners of the black square, px, OpenCV order (marker's top-left, top-right, bottom-right,
        bottom-left, i.e. clockwise in the image).
    perimeter_px : float
        Perimeter of the corner polygon, px.
    upscaled : bool
        True when the marker was decoded only in an upscaled crop.

    """

    id: int
    corners: np.ndarray
    perimeter_px: float
    upscaled: bool = False


def _perimeter(c):
    return float(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).sum())


class _OpenCVAruco:
    """Version-independent call of the OpenCV ArUco detector."""

    def __init__(self, dictionary, params, corner_offset=0.0):
        self.dictionary = dictionary
        self.params = params
        self.corner_offset = float(corner_offset)
        self._detector = None
        if hasattr(cv2.aruco, 'ArucoDetector'):
            self._detector = cv2.aruco.ArucoDetector(dictionary, params)

    def __call__(self, gray):
        if self._detector is not None:
            corners, ids, rejected = self._detector.detectMarkers(gray)
        else:
            corners, ids, rejected = cv2.aruco.detectMarkers(gray, self.dictionary, parameters=self.params)
        ids = [] if ids is None else [int(i) for i in np.asarray(ids).ravel()]
        corners = [np.asarray(c, dtype=np.float64).reshape(4, 2) + self.corner_offset for c in corners]
        rejected = [np.asarray(c, dtype=np.float64).reshape(4, 2) for c in (rejected or [])]
        return ids, corners, rejected


def _line_intersection(p1, d1, p2, d2):
    a = np.array([d1, -d2]).T
    if abs(np.linalg.det(a)) < 1e-9:
        return None
    t = np.linalg.solve(a, p2 - p1)
    return p1 + t[0] * d1


def refine_corners_edge(gray, corners, n_cells, iterations=2, min_contrast=8.0):
    """
    Unbiased square corners from half-level edge crossings.

    Parameters
    ----------
    gray : ndarray, shape (h, w), uint8 or float
        The image.
    corners : array_like, shape (4, 2)
        Initial corners, px, within about one bit cell of the truth.
    n_cells : int
        Bit cells across the marker including its black border (e.g. 8 for AprilTag 36h11, 6 for 4x4).
    iterations : int
        Line-fit passes (each re-centres the profiles on the previous estimate).
    min_contrast : float
        Minimum black/white difference of a profile, grey levels.

    Returns
    -------
    ndarray, shape (4, 2)
        Refined corners, px; the input corners when the fit is not trustworthy (too few edge points,
        degenerate lines, or a move larger than ``max(2 px, 15 % of a side)``).

    """
    img = np.asarray(gray, dtype=np.float32)
    start = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    c = start.copy()
    for _ in range(max(1, int(iterations))):
        centre = c.mean(axis=0)
        lines = []
        for i in range(4):
            a, b = c[i], c[(i + 1) % 4]
            d = b - a
            side = float(np.linalg.norm(d))
            if side < 4.0:
                return start
            d /= side
            n = np.array([d[1], -d[0]])
            if np.dot(0.5 * (a + b) - centre, n) < 0:
                n = -n  # outward normal
            half = max(0.8 * side / n_cells, 1.0)  # stay within the black border cell and the white margin
            k = max(int(side / 1.5), 6)
            t = np.linspace(0.12, 0.88, k) * side
            s = np.arange(-half, half + 1e-9, 0.25)
            pts = a[None, None, :] + t[:, None, None] * d + s[None, :, None] * n
            prof = cv2.remap(img, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                             cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
            lo = prof[:, s <= 0].min(axis=1)
            hi = prof[:, s >= 0].max(axis=1)
            mid = 0.5 * (lo + hi)
            above = prof >= mid[:, None]
            rising = ~above[:, :-1] & above[:, 1:]
            dist = np.where(rising, np.abs(s[None, :-1] + 0.125), np.inf)
            j = np.argmin(dist, axis=1)
            ok = np.isfinite(dist[np.arange(k), j]) & (hi - lo >= min_contrast)
            if ok.sum() < 3:
                return start
            rows = np.nonzero(ok)[0]
            jj = j[rows]
            p0 = prof[rows, jj]
            p1 = prof[rows, jj + 1]
            frac = (mid[rows] - p0) / np.maximum(p1 - p0, 1e-9)
            sc = s[jj] + frac * (s[jj + 1] - s[jj])
            edge = a + t[rows, None] * d + sc[:, None] * n
            for _ in range(2):  # total least squares line, then once more without outliers
                m = edge.mean(axis=0)
                _, _, vt = np.linalg.svd(edge - m)
                resid = np.abs((edge - m) @ vt[1])
                keep = resid <= max(3.0 * np.median(resid) * 1.4826, 0.2)
                if keep.sum() < 3 or keep.all():
                    break
                edge = edge[keep]
            m = edge.mean(axis=0)
            _, _, vt = np.linalg.svd(edge - m)
            lines.append((m, vt[0]))
        new = []
        for i in range(4):
            p = _line_intersection(lines[(i - 1) % 4][0], lines[(i - 1) % 4][1], lines[i][0], lines[i][1])
            if p is None:
                return start
            new.append(p)
        new = np.array(new)
        side_mean = _perimeter(start) / 4.0
        if np.abs(new - start).max() > max(2.0, 0.15 * side_mean):
            return start
        c = new
    return c


class FiducialDetector:
    """
    Detect markers of one predefined dictionary.

    Parameters
    ----------
    dictionary_name : str
        Any OpenCV predefined dictionary, e.g. ``'DICT_4X4_50'``, ``'DICT_APRILTAG_36h11'``,
        ``'DICT_ARUCO_ORIGINAL'`` (case-insensitive).  Unknown names raise ``ValueError`` listing the valid
        ones.
    params : DetectorParams, optional
        Segmentation / refinement settings; the measured defaults when omitted.

    """

    def __init__(self, dictionary_name='DICT_4X4_50', params=None):
        self.dictionary_name = str(dictionary_name)
        self.dictionary = get_dictionary(dictionary_name)
        self.params = params if params is not None else DetectorParams()
        self.params.validate()
        marker_size = int(getattr(self.dictionary, 'markerSize', 0) or 0)
        if marker_size <= 0:
            raise ValueError('dictionary %s reports no marker size' % dictionary_name)
        self.n_cells = marker_size + 2  # one black border cell on each side
        april = self.params.corner_refinement == 'apriltag'
        self._main = _OpenCVAruco(self.dictionary, self.params.to_opencv(),
                                  corner_offset=APRILTAG_CORNER_OFFSET if april else 0.0)
        # AprilTag-style quad fitting decodes the upscaled crops of small tags most often (measured)
        self._crop = _OpenCVAruco(self.dictionary, self.params.to_opencv(refinement='apriltag'),
                                  corner_offset=APRILTAG_CORNER_OFFSET)
        self.n_upscaled = 0

    def detect(self, gray):
        """
        Find markers.

        Parameters
        ----------
        gray : ndarray, shape (h, w), uint8
            Grey image (convert colour / Bayer first, e.g. with ``image_encoding.decode_image``).

        Returns
        -------
        list of Detection
            In detection order; several detections may share an id (the caller decides what that means).

        """
        gray = np.asarray(gray)
        if gray.ndim != 2:
            raise ValueError('detect() needs a single-channel image, got shape %s' % (gray.shape,))
        if gray.dtype != np.uint8:
            raise ValueError('detect() needs a uint8 image, got %s' % gray.dtype)
        if gray.shape[0] < 8 or gray.shape[1] < 8:
            return []
        ids, corners, rejected = self._main(gray)
        found = [(i, c, False) for i, c in zip(ids, corners)]
        if self.params.upscale_small and int(self.params.upscale_factor) > 1:
            found.extend(self._rescue_small(gray, rejected, [c for _, c, _ in found]))
        out = []
        for i, c, up in found:
            if self.params.corner_refinement == 'edge':
                passes = min(3, max(1, self.params.corner_refinement_max_iterations))
                c = refine_corners_edge(gray, c, self.n_cells, iterations=passes,
                                        min_contrast=self.params.min_edge_contrast)
            if not np.all(np.isfinite(c)):
                warnings.warn('marker %d: non-finite corners dropped' % i)
                continue
            out.append(Detection(id=int(i), corners=np.asarray(c, dtype=np.float64),
                                 perimeter_px=_perimeter(c), upscaled=up))
        return out

    def _rescue_small(self, gray, rejected, accepted):
        h, w = gray.shape
        s = int(self.params.upscale_factor)
        taken = [c.mean(axis=0) for c in accepted]
        sides = [_perimeter(c) / 4.0 for c in accepted]
        out = []
        for cand in rejected:
            side = _perimeter(cand) / 4.0
            centre = cand.mean(axis=0)
            if side > self.params.upscale_max_side_px or side < 3.0:
                continue
            if any(np.linalg.norm(centre - t) < 0.3 * max(side, sd) for t, sd in zip(taken, sides)):
                continue
            m = int(np.ceil(0.6 * side)) + 2
            x0, y0 = max(int(cand[:, 0].min()) - m, 0), max(int(cand[:, 1].min()) - m, 0)
            x1, y1 = min(int(cand[:, 0].max()) + m + 1, w), min(int(cand[:, 1].max()) + m + 1, h)
            crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC)
            ids, corners, _ = self._crop(crop)
            best = None
            for i, c in zip(ids, corners):
                c = (c + 0.5) / s - 0.5 + np.array([x0, y0], dtype=np.float64)
                dist = float(np.linalg.norm(c.mean(axis=0) - centre))
                if dist < 0.3 * side and (best is None or dist < best[0]):
                    best = (dist, i, c)
            if best is None:
                continue
            out.append((best[1], best[2], True))
            taken.append(best[2].mean(axis=0))
            sides.append(side)
            self.n_upscaled += 1
        return out
