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
import math
import warnings

import cv2
import numpy as np

from dynarray_ros.vision.image_encoding import BAYER_PATTERNS, bayer_channel_index, demosaic_linear
from dynarray_ros.vision.marker_quad import offset_quad

REFINEMENTS = ('none', 'subpixel', 'contour', 'apriltag', 'edge')
# 'subpixel' runs cv2.cornerSubPix here with a window scaled to the bit cell: OpenCV < 4.9 uses a fixed
# window that drags corners of small markers into their bits (measured 2.1 px RMS on 4.8.1 renders)
_CV_REFINE = {'none': 'CORNER_REFINE_NONE', 'subpixel': 'CORNER_REFINE_NONE',
              'contour': 'CORNER_REFINE_CONTOUR', 'apriltag': 'CORNER_REFINE_APRILTAG',
              'edge': 'CORNER_REFINE_NONE'}
# OpenCV's CORNER_REFINE_APRILTAG returns corners in the AprilTag library's pixel convention, +0.5 px in x
# and y from every other ArUco method (measured on exact renders: mean error (+0.45, +0.46) px)
APRILTAG_CORNER_OFFSET = -0.5
_CV_REFINE_VALUES = {'CORNER_REFINE_NONE': 0, 'CORNER_REFINE_SUBPIX': 1,
                     'CORNER_REFINE_CONTOUR': 2, 'CORNER_REFINE_APRILTAG': 3}


def random_match_rate(dictionary, error_correction_rate=0.6):
    """
    Probability that a random bit pattern decodes as some marker of ``dictionary``.

    Parameters
    ----------
    dictionary : cv2.aruco.Dictionary
        The dictionary.
    error_correction_rate : float
        Fraction of the dictionary's correctable bits the decoder accepts (OpenCV's rule).

    Returns
    -------
    float
        ``4 n_codes V(bits, t) / 2^bits`` with ``t = floor(maxCorrectionBits * rate)`` and ``V`` the
        Hamming-ball volume: 2.7e-4 for DICT_APRILTAG_36h11, 3.1e-3 for DICT_4X4_50, 6.1e-2 for
        DICT_4X4_1000.

    """
    bits = int(dictionary.markerSize) ** 2
    n_codes = int(np.asarray(dictionary.bytesList).shape[0])
    t = int(int(getattr(dictionary, 'maxCorrectionBits', 0)) * float(error_correction_rate))
    volume = sum(math.comb(bits, i) for i in range(t + 1))
    return float(min(1.0, 4.0 * n_codes * volume / 2.0 ** bits))


def dictionary_names():
    """Names of the predefined OpenCV dictionaries this OpenCV build offers, e.g. ``'DICT_4X4_50'``."""
    return sorted(n for n in dir(cv2.aruco)
                  if n.startswith('DICT_') and isinstance(getattr(cv2.aruco, n), int))


# Correctable bits of the families whose OpenCV < 5 tables are wrong (4.8/4.10 ship 0 for the AprilTag
# families, i.e. no error correction at all, and 12 for ARUCO_MIP_36h12); these are OpenCV 5's values,
# floor((minimum Hamming distance - 1) / 2) of each family.
_CORRECTION_BITS = {'DICT_APRILTAG_16h5': 2, 'DICT_APRILTAG_25h9': 4, 'DICT_APRILTAG_36h10': 4,
                    'DICT_APRILTAG_36h11': 5, 'DICT_ARUCO_MIP_36h12': 5, 'DICT_ARUCO_ORIGINAL': 1}


def get_dictionary(name):
    """
    Return the OpenCV predefined dictionary called ``name`` (case-insensitive).

    The correctable bits of the AprilTag / ARUCO_MIP / ARUCO_ORIGINAL families are set to OpenCV 5's
    values on every OpenCV version (4.x has 0 for AprilTag 36h11, so a single misread bit loses the tag).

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
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, lookup[key]))
    fixed = {k.upper(): v for k, v in _CORRECTION_BITS.items()}.get(key)
    if fixed is not None and int(getattr(dictionary, 'maxCorrectionBits', fixed)) != fixed:
        try:
            dictionary.maxCorrectionBits = fixed
        except (AttributeError, TypeError):  # read-only binding: keep OpenCV's value
            pass
    return dictionary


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
        Largest half window, px, of ``'subpixel'`` (which uses half a bit cell when smaller).
    corner_refinement_max_iterations : int
        Iterations of the OpenCV refinements.
    corner_refinement_min_accuracy : float
        Convergence threshold, px, of the OpenCV refinements.
    second_pass_max_match_rate : float
        The second pass (model fit, upscaled crop) runs only for dictionaries in which a random bit pattern
        decodes with probability below this (``random_match_rate``): it is off for the dense
        DICT_4X4_250, DICT_4X4_1000 and DICT_APRILTAG_16h5, whose codes match textures too often.
    model_decode : bool
        Decode candidates OpenCV could not (up to ``upscale_max_side_px``) by fitting a blurred bit-cell
        model to their pixels (:func:`decode_quad_model`); independent of the OpenCV version.
    model_decode_max_side_px : float
        Largest candidate (mean side, px) given to the model fit; larger ones only to the upscaled pass.
    upscale_small : bool
        Then re-decode the remaining small candidates in an upscaled crop with OpenCV.
    upscale_factor : int
        Upscaling factor of those crops (2..4).
    upscale_max_side_px : float
        Only candidates with a mean side below this (px) are re-decoded (model or upscaled).
    upscale_margin : float
        Context kept around a re-decoded candidate, in sides (the white quiet zone must be inside).
    detect_inverted_marker : bool
        Also accept white-on-black markers.
    min_edge_contrast : float
        Minimum black/white difference, grey levels, of an edge profile used by ``'edge'``.
    edge_passes : int
        Line-fit passes of ``'edge'`` (each re-centres the edge profiles on the previous corners).
    model_refine_max_side_px : float
        With ``'edge'``: markers whose mean side is at most this (px) get their corners from a fit of
        the blurred printed pattern (:func:`refine_corners_model`; CPU per marker about 8 ms at 21 px on
        a 2-core machine, ``bench/bench_mic_localizer.py``, growing with its pixel count): about half the
        per-scene corner error of the edge fit.  0 turns it off.
    model_refine_margin_cells : float
        White quiet zone the pattern fit uses, bit cells (the print must have at least this much).
    camera_gamma : float
        Encoding gamma of the camera (output = linear ** (1 / gamma)); 1 for a linear camera, about 2.2
        for sRGB-like output.  Values other than 1 are undone before detection (a uint8 lookup for
        segmentation and decoding, float linear light for the corner refinement): on a gamma-encoded
        blurred edge the half-way level lies on the dark side, ~0.3 px per side at 0.7 px blur.
    edge_offset_px : float
        Outward shift of every side of the refined quad, px (``calibration.offset_quad``): the edge
        offset that ``calibration.refine_focal_length(fit_edge_offset=True)`` fitted for this detector.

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
    second_pass_max_match_rate: float = 0.01
    model_decode: bool = True
    model_decode_max_side_px: float = 32.0
    upscale_small: bool = True
    upscale_factor: int = 3
    upscale_max_side_px: float = 60.0
    upscale_margin: float = 0.6
    detect_inverted_marker: bool = False
    min_edge_contrast: float = 8.0
    edge_passes: int = 2
    model_refine_max_side_px: float = 80.0
    model_refine_margin_cells: float = 0.5
    camera_gamma: float = 1.0
    edge_offset_px: float = 0.0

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
        if int(self.edge_passes) < 1:
            raise ValueError('edge_passes must be >= 1')
        if not 0.0 <= float(self.model_refine_margin_cells) <= 2.0:
            raise ValueError('model_refine_margin_cells must be within 0..2 cells')
        if not (math.isfinite(float(self.camera_gamma)) and 0.2 <= float(self.camera_gamma) <= 5.0):
            raise ValueError('camera_gamma must be within 0.2..5 (1 = linear camera), got %r'
                             % (self.camera_gamma,))
        if not (math.isfinite(float(self.edge_offset_px)) and abs(float(self.edge_offset_px)) <= 3.0):
            raise ValueError('edge_offset_px must be a finite shift within +-3 px, got %r'
                             % (self.edge_offset_px,))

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
        True when the marker was decoded only by the second pass (bit-cell model fit or upscaled crop);
        its corners are then always edge-fitted.

    """

    id: int
    corners: np.ndarray
    perimeter_px: float
    upscaled: bool = False


# the next and the previous corner of each corner of a quad (np.roll by -1 and +1 along axis 0)
_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])


def _perimeter(c):
    return float(np.linalg.norm(c - np.asarray(c)[_NEXT], axis=1).sum())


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


_BORDER_RINGS = {}


def _border_rings(n_cells):
    """Sample points (3, 2 r) in grid cells half a cell inside, then half a cell outside the quad's sides."""
    P = _BORDER_RINGS.get(n_cells)
    if P is None:
        n = float(n_cells)
        u = np.linspace(0.25, n - 0.25, 4 * n_cells)
        rings = []
        for off in (0.5, -0.5):  # inside, outside
            lo, hi = np.full_like(u, off), np.full_like(u, n - off)
            sides = [np.stack([u, lo]), np.stack([u, hi]), np.stack([lo, u]), np.stack([hi, u])]
            rings.append(np.concatenate(sides, axis=1))
        P = np.vstack([np.concatenate(rings, axis=1), np.ones(2 * rings[0].shape[1])])
        P.flags.writeable = False
        _BORDER_RINGS[n_cells] = P
    return P


def _border_contrast(gray, quad, n_cells):
    """Median grey level half a cell outside the quad minus half a cell inside (its black border)."""
    n = float(n_cells)
    src = np.array([[0, 0], [n, 0], [n, n], [0, n]], dtype=np.float32)
    H = cv2.getPerspectiveTransform(src, np.asarray(quad, dtype=np.float32)).astype(np.float64)
    P = _border_rings(int(n_cells))
    U = H @ P
    x = (U[0] / U[2]).astype(np.float32)[None]
    y = (U[1] / U[2]).astype(np.float32)[None]
    v = cv2.remap(gray, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64).ravel()
    half = P.shape[1] // 2
    return float(np.median(v[half:]) - np.median(v[:half]))


def _cell_fractions(Hi, x0, y0, bw, bh, ss, n, k):
    """
    Area fraction (bh, bw, k) float32 of every pixel of the box inside each cell of the marker grid.

    ``Hi`` (3, 3) maps image px to grid cells; the cells are the (n + 2)^2 of the marker with its one-cell
    margin (row-major), then one label for everything further out.  ``ss`` x ``ss`` samples per pixel.
    """
    m = n + 2
    # the samples laid out (pixel row, pixel column, sub-row, sub-column): no transpose to group them
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    sx = (x0 + np.arange(bw))[None, :, None, None] + sub[None, None, None, :]
    sy = (y0 + np.arange(bh))[:, None, None, None] + sub[None, None, :, None]
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):  # beyond the horizon: NaN/inf
        wg = Hi[2, 0] * sx + Hi[2, 1] * sy + Hi[2, 2]
        gx = (Hi[0, 0] * sx + Hi[0, 1] * sy + Hi[0, 2]) / wg
        gy = (Hi[1, 0] * sx + Hi[1, 1] * sy + Hi[1, 2]) / wg
        inside = (gx >= -1) & (gx < n + 1) & (gy >= -1) & (gy < n + 1)
        lab = np.where(inside, (np.floor(gy) + 1.0) * m + np.floor(gx) + 1.0, float(m * m)).astype(np.int64)
    lab += (np.arange(bh * bw, dtype=np.int64) * k).reshape(bh, bw, 1, 1)
    # counts of ss^2 samples: exact in float32, and so is the division by a power of two or not
    counts = np.bincount(lab.ravel(), minlength=bh * bw * k).astype(np.float32)
    return (counts / np.float32(ss * ss)).reshape(bh, bw, k)


def decode_quad_model(gray, quad, dictionary, n_cells, error_correction_rate=0.6,
                      blur_sigmas_px=(0.8, 0.5, 1.2), border_error_rate=0.35, min_contrast=16.0,
                      supersample=4):
    """
    Decode a candidate square by fitting a blurred model of its bit cells to the pixels.

    At 1.5-2.5 px per bit a pixel mixes several cells and sampling cell centres misreads bits.  Here the
    intensity of every pixel around the quad is modelled as ``sum_c u_c A_c(x)``: ``A_c`` is the area
    fraction of cell ``c`` (a bit, a border cell or a cell of the one-cell margin around the marker)
    inside the pixel, blurred by a Gaussian of ``blur_sigmas_px``, and ``u_c`` the unknown grey level of
    the cell, found by (slightly regularised) least squares.  The cell levels are thresholded half-way
    between the black border and the white margin; at least 75 % of the margin cells must read white
    (rejects squares of texture inside larger patterns), and the bits are decoded with OpenCV's hard
    rule.

    Parameters
    ----------
    gray : ndarray, shape (h, w), uint8
        The image.
    quad : array_like, shape (4, 2)
        Candidate corners, px, clockwise in the image (as OpenCV returns them).
    dictionary : cv2.aruco.Dictionary
        Dictionary to identify the bits in.
    n_cells : int
        Cells across the marker including its black border.
    error_correction_rate : float
        Fraction of the dictionary's correctable bits accepted.
    blur_sigmas_px : tuple of float
        Blur hypotheses, px; the first is tried alone, the others when it does not decode (the better
        fitting of them is used).
    border_error_rate : float
        Fraction of border cells allowed to read white.
    min_contrast : float
        Minimum white-margin minus black-border level, grey levels.
    supersample : int
        Sub-samples per pixel side for the area fractions.

    Returns
    -------
    (int, ndarray (4, 2)) or None
        Marker id and its corners (edge-refined, rotated into OpenCV's marker order), or None.

    """
    q = refine_corners_edge(gray, quad, n_cells)
    n = int(n_cells)
    src = np.array([[0, 0], [n, 0], [n, n], [0, n]], dtype=np.float32)
    try:
        H = cv2.getPerspectiveTransform(src, q.astype(np.float32)).astype(np.float64)
        Hi = cv2.getPerspectiveTransform(q.astype(np.float32), src).astype(np.float64)
    except cv2.error:
        return None
    ring = np.array([[-1.5, -1.5, 1.0], [n + 1.5, -1.5, 1.0], [n + 1.5, n + 1.5, 1.0], [-1.5, n + 1.5, 1.0]])
    r = H @ ring.T
    if not np.all(r[2] * np.sign(r[2, 0]) > 1e-9):  # the margin crosses the horizon: a degenerate quad
        return None
    r = (r[:2] / r[2]).T
    h, w = gray.shape
    x0, x1 = int(max(np.floor(r[:, 0].min()) - 1, 0)), int(min(np.ceil(r[:, 0].max()) + 2, w))
    y0, y1 = int(max(np.floor(r[:, 1].min()) - 1, 0)), int(min(np.ceil(r[:, 1].max()) + 2, h))
    bw, bh = x1 - x0, y1 - y0
    if bw < 4 or bh < 4 or bw * bh > 40000:
        return None
    ss = int(supersample)
    m = n + 2
    k = m * m + 1
    frac = _cell_fractions(Hi, x0, y0, bw, bh, ss, n, k)
    PX, PY = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    P = Hi @ np.stack([PX.ravel(), PY.ravel(), np.ones(PX.size)])
    with np.errstate(divide='ignore', invalid='ignore'):
        px, py = P[0] / P[2], P[1] / P[2]
    use = (px > -1.2) & (px < n + 1.2) & (py > -1.2) & (py < n + 1.2)
    obs = gray[y0:y1, x0:x1].astype(np.float64).ravel()[use]
    obs32 = obs.astype(np.float32)
    ring = np.zeros((m, m), dtype=bool)  # the white margin
    ring[[0, -1], :] = True
    ring[:, [0, -1]] = True
    border = np.zeros((m, m), dtype=bool)  # the black border
    border[1:-1, 1:-1] = True
    border[2:-2, 2:-2] = False

    def fit(sigma):
        # OpenCV filters at most 512 channels at once
        blurred = [cv2.GaussianBlur(np.ascontiguousarray(frac[..., j:j + 256]), (0, 0), sigma)
                   .reshape(bh, bw, -1) for j in range(0, k, 256)]
        blurred = blurred[0] if len(blurred) == 1 else np.concatenate(blurred, axis=2)
        A = np.ascontiguousarray(blurred.reshape(-1, k)[use], dtype=np.float32)
        lam = 1e-3  # pulls cells no pixel constrains to the mean level
        # OpenCV's gemm: numpy's threaded BLAS took 50-140 ms for this product on a busy 2-core machine
        AtA = cv2.gemm(A, A, 1.0, None, 0.0, flags=cv2.GEMM_1_T).astype(np.float64) + lam * np.eye(k)
        Atb = (A.T @ obs32).astype(np.float64) + lam * float(obs.mean())
        ok, u = cv2.solve(AtA, Atb.reshape(-1, 1), flags=cv2.DECOMP_CHOLESKY)
        if not ok:
            return np.inf, np.full(k, np.nan)
        u = u.ravel()
        return float(np.mean((A @ u.astype(np.float32) - obs32) ** 2)), u

    def identify(u):
        if not np.all(np.isfinite(u)):
            return None
        cells = u[:m * m].reshape(m, m)
        black, white = float(np.median(cells[border])), float(np.median(cells[ring]))
        if white - black < min_contrast:
            return None
        bits = (cells > 0.5 * (black + white)).astype(np.uint8)
        if bits[border].sum() > int(border_error_rate * (4 * n - 4)):
            return None
        # a marker sits in a white margin; a square of texture inside a bigger pattern does not
        if bits[ring].mean() < 0.75:
            return None
        inner = np.ascontiguousarray(bits[2:-2, 2:-2])
        ok, mid, rot = dictionary.identify(inner, float(error_correction_rate))
        if not ok:
            return None
        return int(mid), np.roll(q, -((4 - int(rot)) % 4), axis=0)

    sigmas = list(blur_sigmas_px)
    found = identify(fit(sigmas[0])[1])
    if found is None and len(sigmas) > 1:
        found = identify(min((fit(sg) for sg in sigmas[1:]), key=lambda x: x[0])[1])
    return found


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
    start = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    sides0 = np.linalg.norm(start - start[_NEXT], axis=1)
    if sides0.min() < 4.0 or not np.all(np.isfinite(start)):
        return start
    # work on a float crop around the quad only
    pad = int(np.ceil(max(0.8 * sides0.max() / n_cells, 1.0))) + 4
    h, w = np.shape(gray)[:2]
    x0 = max(int(np.floor(start[:, 0].min())) - pad, 0)
    y0 = max(int(np.floor(start[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(start[:, 0].max())) + pad + 1, w)
    y1 = min(int(np.ceil(start[:, 1].max())) + pad + 1, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return start
    img = np.asarray(gray[y0:y1, x0:x1], dtype=np.float32)
    origin = np.array([x0, y0], dtype=np.float64)
    c = start - origin
    k = max(int(sides0.max() / 1.5), 6)
    n_s = 2 * int(np.ceil(max(0.8 * sides0.max() / n_cells, 1.0) / 0.25)) + 1
    unit = np.linspace(-1.0, 1.0, n_s)
    frac_t = np.linspace(0.12, 0.88, k)
    for _ in range(max(1, int(iterations))):
        a = c
        b = c[_NEXT]
        d = b - a
        side = np.linalg.norm(d, axis=1)
        if side.min() < 4.0:
            return start
        d = d / side[:, None]
        n = np.stack([d[:, 1], -d[:, 0]], axis=1)
        outward = np.einsum('ij,ij->i', 0.5 * (a + b) - c.mean(axis=0), n) < 0
        n[outward] *= -1.0
        # profiles stay within the black border cell and the white margin: +-0.8 cell
        half = np.maximum(0.8 * side / n_cells, 1.0)
        s = half[:, None] * unit[None, :]                                   # (4, n_s)
        t = side[:, None] * frac_t[None, :]                                 # (4, k)
        pts = (a[:, None, None, :] + t[:, :, None, None] * d[:, None, None, :]
               + s[:, None, :, None] * n[:, None, None, :])                 # (4, k, n_s, 2)
        prof = cv2.remap(img, pts[..., 0].reshape(4 * k, n_s).astype(np.float32),
                         pts[..., 1].reshape(4 * k, n_s).astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).astype(np.float64).reshape(4, k, n_s)
        inner = unit <= 0
        lo = prof[:, :, inner].min(axis=2)
        hi = prof[:, :, ~inner | (unit == 0)].max(axis=2)
        mid = 0.5 * (lo + hi)
        above = prof >= mid[..., None]
        rising = ~above[..., :-1] & above[..., 1:]
        centre_dist = np.abs(0.5 * (unit[:-1] + unit[1:]))
        dist = np.where(rising, centre_dist[None, None, :], np.inf)
        j = np.argmin(dist, axis=2)                                          # (4, k)
        jd = np.take_along_axis(dist, j[..., None], axis=2)[..., 0]
        ok = np.isfinite(jd) & (hi - lo >= min_contrast)
        p0 = np.take_along_axis(prof, j[..., None], axis=2)[..., 0]
        p1 = np.take_along_axis(prof, (j + 1)[..., None], axis=2)[..., 0]
        f = (mid - p0) / np.maximum(p1 - p0, 1e-9)
        s0 = np.take_along_axis(s, j, axis=1)
        s1 = np.take_along_axis(s, j + 1, axis=1)
        sc = s0 + f * (s1 - s0)
        edge = a[:, None, :] + t[..., None] * d[:, None, :] + sc[..., None] * n[:, None, :]   # (4, k, 2)
        count = ok.sum(axis=1)
        if count.min() < 3:
            return start
        # the four sides at once: a line fit, then once more without the outliers (corners of clutter,
        # bits) where at least 3 points remain
        m, u = _fit_lines(edge, ok)
        resid = np.abs((edge[..., 0] - m[:, :1]) * -u[:, 1:] + (edge[..., 1] - m[:, 1:]) * u[:, :1])
        keep = ok & (resid <= np.maximum(3.0 * 1.4826 * _masked_median(resid, ok, count), 0.2)[:, None])
        n_keep = keep.sum(axis=1)
        again = (n_keep >= 3) & (n_keep < count)
        if np.any(again):
            m2, u2 = _fit_lines(edge, keep)
            m[again], u[again] = m2[again], u2[again]
        # corner i: where side i - 1 meets side i
        p1, d1, p2, d2 = m[_PREV], u[_PREV], m, u
        det = d2[:, 0] * d1[:, 1] - d1[:, 0] * d2[:, 1]
        if np.abs(det).min() < 1e-9:
            return start
        dq = p2 - p1
        new = p1 + ((d2[:, 0] * dq[:, 1] - dq[:, 0] * d2[:, 1]) / det)[:, None] * d1
        if np.abs(new + origin - start).max() > max(2.0, 0.15 * float(sides0.mean())):
            return start
        c = new
    return c + origin


def marker_black_cells(dictionary, marker_id, n_cells):
    """
    Return the printed pattern of one marker: ``(n_cells, n_cells)`` bool, True = black, row 0 at the top.

    ``n_cells`` counts the black border (one cell each side); corner 0 of a ``Detection`` is the top-left
    of this grid.
    """
    if hasattr(cv2.aruco, 'generateImageMarker'):
        img = cv2.aruco.generateImageMarker(dictionary, int(marker_id), int(n_cells), borderBits=1)
    else:  # OpenCV < 4.7
        img = cv2.aruco.drawMarker(dictionary, int(marker_id), int(n_cells), borderBits=1)
    return np.asarray(img) < 128


def _homographies4(a, b):
    """
    Exact float64 homographies (k, 3, 3) mapping each set of 4 points ``a`` (k, 4, 2) onto ``b`` (4, 2).

    One batched 8x8 solve for all k (the fit's finite differences need 8 at a time).
    """
    x, y = a[..., 0], a[..., 1]
    u, v = b[:, 0], b[:, 1]
    A = np.zeros(a.shape[:-2] + (4, 2, 8))
    A[..., 0, 0], A[..., 0, 1], A[..., 0, 2] = x, y, 1.0
    A[..., 1, 3], A[..., 1, 4], A[..., 1, 5] = x, y, 1.0
    A[..., 0, 6], A[..., 0, 7] = -u * x, -u * y
    A[..., 1, 6], A[..., 1, 7] = -v * x, -v * y
    r = np.broadcast_to(b.reshape(8, 1), a.shape[:-2] + (8, 1))
    h = np.linalg.solve(A.reshape(a.shape[:-2] + (8, 8)), r)[..., 0]
    return np.concatenate([h, np.ones(h.shape[:-1] + (1,))], axis=-1).reshape(a.shape[:-2] + (3, 3))


def _homography4(a, b):
    """Exact float64 homography (3, 3) mapping the 4 points ``a`` (4, 2) onto ``b`` (4, 2)."""
    rows = []  # from Python floats: 11 us a call against 19 us filling an 8x8 array row by row
    for (x, y), (u, v) in zip(np.asarray(a, dtype=np.float64).tolist(),
                              np.asarray(b, dtype=np.float64).tolist()):
        rows.append([x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y])
        rows.append([0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y])
    return np.append(np.linalg.solve(np.array(rows), np.ravel(b).astype(np.float64)), 1.0).reshape(3, 3)


def refine_corners_model(image, corners, black_cells, margin_cells=0.5, sigma0_px=0.8, max_move_px=1.0,
                         min_contrast=8.0, return_info=False, channels=None):
    """
    Corners of a decoded marker from a least-squares fit of its blurred printed pattern to the pixels.

    On small tags (below ~40 px side, ~3 px per bit) the half-level edge fit has few pixels per side and
    the bits next to the border pull its black level: measured 0.036 px per-side scatter at 19 px, fixed
    per scene.  Here every pixel of the marker and of ``margin_cells`` of its white quiet zone is
    modelled as ``W(x) (1 - M(x)) + B(x) M(x)``, with ``M`` the black-cell coverage of the known pattern
    through the homography of the four corners, blurred by a Gaussian of ``sigma`` (defocus, demosaic
    and pixel area together; separable along the marker axes, its local scale from the homography), and
    ``W``, ``B`` white and black levels that vary linearly across the marker (lighting gradient).  The
    levels are solved linearly inside a Gauss-Newton fit of the 8 corner coordinates and ``sigma``; a
    second fit leaves out gross outliers and every third of a side's quiet zone that came out darker
    than the white of the bits (a neighbour's mount covering it: up to 0.5 px on that side otherwise).
    Measured at 19 px (realistic renders, gamma-linearized): per-side scatter 0.016 px, and the
    per-scene depth scatter at 3.5 m 0.41 cm against 1.16 cm for ``'edge'``.

    Given the raw samples of a Bayer sensor (``image`` the linearized mosaic, ``channels`` its filter
    sites), every site gets its own white and black levels, so the fit needs no demosaic and no white
    balance.  A demosaic's interpolation is not a Gaussian blur and depends on the edge's phase against
    the 2-px colour grid; fitting its output left a size-dependent side bias (measured -0.015 px at
    19 px, -0.005 px at 44 px, after linearizing) that the raw fit removes (-0.003, +0.002 px), and the
    per-side scatter at 19 px drops from 0.017 to 0.008 px.

    Parameters
    ----------
    image : ndarray, shape (h, w), float or uint8
        Linear-light grey image (undo the camera gamma first), or a linearized raw Bayer mosaic with
        ``channels``.
    corners : array_like, shape (4, 2)
        Start corners, px (from ``refine_corners_edge``), in ``Detection`` order.
    black_cells : ndarray, shape (n, n), bool
        The printed pattern, border included (:func:`marker_black_cells`).
    margin_cells : float
        Width of the quiet zone used, in bit cells (the print must be white that far out).
    sigma0_px : float
        Start blur, px.
    max_move_px : float
        Largest corner move accepted, px.
    min_contrast : float
        Smallest fitted white - black difference accepted, grey levels.
    return_info : bool
        Also return a dict with ``sigma`` (px), ``rms`` (grey levels), ``contrast``, ``outliers``
        (pixels left out of the second fit), ``accepted``.
    channels : ndarray of int, shape (h, w), optional
        Colour filter site of every pixel of ``image`` (``image_encoding.bayer_channel_index``): one pair
        of white/black level planes per site.  ``contrast`` is then the pixel-weighted mean over sites.

    Returns
    -------
    ndarray, shape (4, 2)
        The fitted corners, px; the start corners when the fit is not trusted (a corner at the move
        bound, too little contrast, an inverted print, residuals above a third of the contrast).

    """
    from scipy.optimize import least_squares
    from scipy.special import ndtr
    img = np.asarray(image)
    c0 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    cells = np.asarray(black_cells, dtype=np.float64)
    n = cells.shape[0]
    info = {'sigma': float('nan'), 'rms': float('nan'), 'contrast': float('nan'), 'outliers': 0,
            'accepted': False}
    done = (lambda q: (q, info)) if return_info else (lambda q: q)
    side = float(np.mean(np.linalg.norm(c0 - c0[_NEXT], axis=1)))
    if not np.all(np.isfinite(c0)) or side < 4.0:
        return done(c0)
    pad = int(math.ceil(margin_cells * side / n + 2.0 * max_move_px)) + 2
    h, w = img.shape[:2]
    x0, y0 = max(int(np.floor(c0[:, 0].min())) - pad, 0), max(int(np.floor(c0[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(c0[:, 0].max())) + pad + 1, w)
    y1 = min(int(np.ceil(c0[:, 1].max())) + pad + 1, h)
    centre = c0.mean(axis=0)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    P = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64) - centre
    obs = np.asarray(img[y0:y1, x0:x1], dtype=np.float64).ravel()
    if channels is not None:
        chan = np.asarray(channels)
        if chan.shape[:2] != img.shape[:2]:
            raise ValueError('channels has shape %s but the image %s' % (chan.shape, img.shape))
        site = chan[y0:y1, x0:x1].ravel()
    else:
        site = np.zeros(len(obs), dtype=np.int64)
    grid = np.array([[0.0, 0.0], [n, 0.0], [n, n], [0.0, n]])
    try:
        H0 = _homography4(c0 - centre, grid)
    except np.linalg.LinAlgError:
        return done(c0)
    uv0 = (P @ H0[:2, :2].T + H0[:2, 2]) / (P @ H0[2, :2] + H0[2, 2])[:, None]
    keep = np.all((uv0 >= -margin_cells) & (uv0 <= n + margin_cells), axis=1)
    P, obs, uv0 = P[keep], obs[keep], uv0[keep]
    if len(obs) < 4 * n * n:  # the marker is cut by the image border
        return done(c0)
    sites, site = np.unique(site[keep], return_inverse=True)
    n_sites = len(sites)
    site_count = np.bincount(site, minlength=n_sites).astype(np.float64)
    if n_sites > 1:
        # the pixels grouped by site, so that each site's rows are one contiguous slice
        order = np.argsort(site, kind='stable')
        P, obs, uv0, site = P[order], obs[order], uv0[order], site[order]
    bounds = np.r_[0, np.cumsum(site_count).astype(np.int64)]
    members = [slice(int(bounds[j]), int(bounds[j + 1])) for j in range(n_sites)]
    n_par = 6 * n_sites
    X = P / side
    X1 = np.c_[np.ones(len(X)), X]
    edges = np.arange(n + 1, dtype=np.float64)
    # the quiet zone beyond each side (a neighbour's mount or a shadow may darken one of them)
    outside = np.any((uv0 < 0) | (uv0 > n), axis=1)
    du, dv = uv0[:, 0] - 0.5 * n, uv0[:, 1] - 0.5 * n
    sector = np.where(np.abs(du) >= np.abs(dv), np.where(du < 0, 0, 1), np.where(dv < 0, 2, 3))
    along = np.where(sector < 2, uv0[:, 1], uv0[:, 0]) * (3.0 / n)   # thirds of each side
    bands = [outside & (sector == k) & (np.clip(along.astype(int), 0, 2) == j)
             for k in range(4) for j in range(3)]
    A6 = np.empty((len(obs), 6))
    P1T = np.ascontiguousarray(np.c_[P, np.ones(len(P))].T)
    eps = 1e-5
    steps = eps * np.eye(8)
    eye6 = 1e-9 * np.eye(6)
    # least_squares asks for the Jacobian at the point whose residuals it has just evaluated: keep that
    # forward pass instead of recomputing it (keyed on the parameters and the weights in use)
    last = {}

    def geometry(q):
        Hi = _homography4(q.reshape(4, 2) - centre, grid)
        wq = P @ Hi[2, :2] + Hi[2, 2]
        return (P @ Hi[:2, :2].T + Hi[:2, 2]) / wq[:, None], Hi, wq

    def cdf(a):
        # the normal cdf where it is not saturated: beyond 8.5 sd it is 1 to float64 precision, or < 1e-17
        F = (a > 0).astype(np.float64)
        near = np.flatnonzero(np.abs(a) < 8.5)   # flat take / put: a quarter faster than a boolean mask
        F.reshape(-1).put(near, ndtr(a.reshape(-1).take(near)))
        return F

    def forward(p):
        key = p.tobytes()
        if last.get('key') == key and last['wts'] is wts:
            return last
        q = c0.ravel() + p[:8]
        sigma = math.exp(p[8])
        uv, Hi, wq = geometry(q)
        # the per-edge arrays are laid out (axis, edge or cell, pixel): the long pixel axis innermost
        # keeps the slices along the edges contiguous
        U = np.ascontiguousarray(uv.T)                             # (2, m)
        # blur scale in cells along each marker axis (2, m): sigma times |d(u or v)/d(pixel)|
        s_ = np.hypot(Hi[:2, :1] - U * Hi[2, 0], Hi[:2, 1:2] - U * Hi[2, 1])
        s_ *= sigma
        s_ /= np.abs(wq)
        a_ = U[:, None, :] - edges[None, :, None]
        a_ /= s_[:, None, :]                                       # (2, n + 1, m): u and v to every edge
        F = cdf(a_)
        w_ = F[:, :-1] - F[:, 1:]                                  # cell weights along u, v (2, n, m)
        wu = w_[0]
        cv_ = cells.T @ w_[1]                                      # (n, m): rows summed with v weights
        Mb = np.einsum('ji,ji->i', cv_, wu)                        # black coverage
        A6[:, 0] = 1.0 - Mb                                        # white bits and quiet zone
        A6[:, 3] = Mb
        np.multiply(X, A6[:, :1], out=A6[:, 1:3])
        np.multiply(X, A6[:, 3:4], out=A6[:, 4:6])
        # one set of level planes per colour filter site (a single set for a grey image); the sites do
        # not share pixels, so the normal equations are block diagonal: one 6x6 solve per site
        Aw = A6 * wts[:, None]
        coef = np.empty(n_par)
        fitted = np.empty(len(obs))
        for j, sl in enumerate(members):
            cj = np.linalg.solve(Aw[sl].T @ A6[sl] + eye6, Aw[sl].T @ obs[sl])
            coef[6 * j:6 * j + 6] = cj
            fitted[sl] = A6[sl] @ cj
        r = fitted
        r -= obs
        r *= wts
        last.clear()
        last.update(key=key, wts=wts, q=q, U=U, s_=s_, a_=a_, wu=wu, cv_=cv_, coef=coef, r=r)
        return last

    def model(p):
        f = forward(p)
        return f['r'], f['coef']

    def jac(p):
        """D r / d p with the levels held (variable projection, Kaufman's approximation)."""
        f = forward(p)
        q, U, s_, a_, wu, cv_ = (f[k] for k in ('q', 'U', 's_', 'a_', 'wu', 'cv_'))
        g = a_ * -0.5
        g *= a_
        np.exp(g, out=g)
        g /= math.sqrt(2.0 * math.pi)                              # the normal pdf at a_
        gd = g[:, :-1] - g[:, 1:]                                  # s * d w / d (u, v)
        # d/d log sigma: a = (u - e) / s  ->  d w / d log s = -(g(a_lo) a_lo - g(a_hi) a_hi)
        ga = g * a_
        sw = ga[:, 1:] - ga[:, :-1]
        cu_ = cells @ wu                                           # (n, m): columns summed with u weights
        cs = f['coef'].reshape(n_sites, 6)
        dl = cs[:, 3:] - cs[:, :3]
        level = np.empty(len(obs))                                 # black - white
        for j, sl in enumerate(members):
            level[sl] = X1[sl] @ dl[j]
        dM_du = np.einsum('ji,ji->i', cv_, gd[0]) / s_[0]
        dM_dv = np.einsum('ji,ji->i', cu_, gd[1]) / s_[1]
        dM_ds = np.einsum('ji,ji->i', cv_, sw[0]) + np.einsum('ji,ji->i', cu_, sw[1])
        J = np.empty((len(obs), 9))
        # the geometry alone (no erf): cheap finite differences of uv, all 8 homographies in one solve
        Hk = _homographies4((q[None, :] + steps).reshape(8, 4, 2) - centre, grid)
        nk = Hk.transpose(1, 0, 2).reshape(24, 3) @ P1T           # (24, m): u, v, w numerators of each
        lw = level * wts
        du_ = nk[:8] / nk[16:]
        du_ -= U[:1]
        du_ *= lw * dM_du / eps
        dv_ = nk[8:16] / nk[16:]
        dv_ -= U[1:]
        dv_ *= lw * dM_dv / eps
        du_ += dv_
        J[:, :8] = du_.T
        J[:, 8] = lw * dM_ds
        return J

    def residuals(p):
        return forward(p)['r']

    p0 = np.zeros(9)
    p0[8] = math.log(sigma0_px)
    lo = np.r_[np.full(8, -max_move_px), math.log(0.2)]
    hi = np.r_[np.full(8, max_move_px), math.log(4.0)]
    wts = np.ones(len(obs))
    try:
        sol = least_squares(residuals, p0, jac=jac, bounds=(lo, hi), x_scale=np.r_[np.full(8, 0.05), 0.1],
                            xtol=1e-3, ftol=1e-6, max_nfev=30)
        _, coef = model(sol.x)
        # once more without gross outliers: a neighbour or its mount covering part of the quiet zone,
        # specular spots; they pull the sides by up to 0.5 px otherwise (measured at 19 px)
        mad = 1.4826 * float(np.median(np.abs(sol.fun)))
        site_contrast = np.abs(coef.reshape(n_sites, 6)[:, 0] - coef.reshape(n_sites, 6)[:, 3])
        contrast_px = np.maximum(site_contrast[site], 1e-9)
        bad = np.abs(sol.fun) > np.maximum(5.0 * mad, 0.12 * contrast_px)
        # and without any third of a side's quiet zone that is darker than the white of the bits
        rel = sol.fun / contrast_px
        for band in bands:
            if band.sum() >= 3 and float(np.median(rel[band])) > 0.04:
                bad |= band
        if 0 < bad.sum() <= 0.35 * len(obs):
            wts = (~bad).astype(np.float64)
            sol = least_squares(residuals, sol.x, jac=jac, bounds=(lo, hi),
                                x_scale=np.r_[np.full(8, 0.05), 0.1], xtol=1e-3, ftol=1e-6, max_nfev=30)
            _, coef = model(sol.x)
    except (np.linalg.LinAlgError, ValueError):
        return done(c0)
    cs = coef.reshape(n_sites, 6)
    info.update(sigma=math.exp(sol.x[8]), rms=float(np.sqrt(np.sum(sol.fun ** 2) / max(wts.sum(), 1.0))),
                contrast=float(np.sum((cs[:, 0] - cs[:, 3]) * site_count) / len(obs)),
                outliers=int(len(obs) - wts.sum()))
    if (np.abs(sol.x[:8]).max() > 0.95 * max_move_px or not info['contrast'] >= min_contrast
            or info['rms'] > info['contrast'] / 3.0 or not np.all(np.isfinite(sol.x))):
        return done(c0)
    info['accepted'] = True
    return done((c0.ravel() + sol.x[:8]).reshape(4, 2))


def side_offsets(corners, true_corners):
    """
    Mean outward offset (4,) px of each side of ``corners`` (4, 2) px from the true side line.

    Side ``i`` joins corner ``i`` and ``i + 1`` of ``true_corners`` (4, 2) px; positive: the detected side
    lies outside the true square (the marker measured too large).  For bias studies on renders.
    """
    det = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    true = np.asarray(true_corners, dtype=np.float64).reshape(4, 2)
    centre = true.mean(axis=0)
    out = []
    for i in range(4):
        p, q = true[i], true[(i + 1) % 4]
        d = (q - p) / np.linalg.norm(q - p)
        n = np.array([d[1], -d[0]])
        n = n if n @ (p - centre) > 0 else -n
        out.append(0.5 * ((det[i] - p) @ n + (det[(i + 1) % 4] - p) @ n))
    return np.array(out)


def _fit_lines(points, mask):
    """
    Total-least-squares lines through the masked points of each row.

    ``points`` (r, k, 2), ``mask`` (r, k) bool (>= 2 per row): centroids (r, 2) and unit directions (r, 2).
    """
    w = mask.astype(np.float64)
    cnt = w.sum(axis=1)
    pts = np.where(mask[..., None], points, 0.0)
    m = pts.sum(axis=1) / cnt[:, None]
    q = (pts - m[:, None, :]) * w[..., None]
    sxx = np.einsum('ij,ij->i', q[..., 0], q[..., 0])
    syy = np.einsum('ij,ij->i', q[..., 1], q[..., 1])
    sxy = np.einsum('ij,ij->i', q[..., 0], q[..., 1])
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return m, np.stack([np.cos(theta), np.sin(theta)], axis=1)


def _masked_median(values, mask, count):
    """Median (r,) of the masked entries of each row of ``values`` (r, k); ``count`` (r,) >= 1 of them."""
    v = np.sort(np.where(mask, values, np.inf), axis=1)
    rows = np.arange(len(v))
    lo = v[rows, (count - 1) // 2]
    hi = v[rows, count // 2]
    return 0.5 * (lo + hi)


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
        self.n_skipped_candidates = 0
        self.n_model_decoded = 0
        self.n_model_refined = 0
        self._cells = {}
        self._sites = {}
        self.random_match_rate = random_match_rate(self.dictionary, self.params.error_correction_rate)
        # a second pass tries ~10 more quads per image; only where a random pattern rarely decodes
        self.second_pass = self.random_match_rate <= self.params.second_pass_max_match_rate
        gamma = float(self.params.camera_gamma)
        if gamma != 1.0:
            linear = (np.arange(256, dtype=np.float64) / 255.0) ** gamma * 255.0
            self._lut_u8 = np.clip(np.rint(linear), 0, 255).astype(np.uint8)
            self._lut_f32 = linear.astype(np.float32)
        else:
            self._lut_u8 = self._lut_f32 = None

    def detect(self, gray, mosaic=None, bayer_pattern=None):
        """
        Find markers.

        Parameters
        ----------
        gray : ndarray, shape (h, w), uint8
            Grey image as the camera encoded it (convert colour / Bayer first, e.g. with
            ``image_encoding.decode_image``); ``params.camera_gamma`` is undone here.
        mosaic : ndarray, shape (h, w), uint8, optional
            The raw Bayer samples ``gray`` was demosaiced from (``DecodedImage.mosaic``).  Segmentation
            and decoding still use ``gray``; the corners are then refined without the camera's demosaic:
            the edge fit on a demosaic of the linearized mosaic (:func:`image_encoding.demosaic_linear`),
            the pattern fit on the linearized raw samples with levels per colour filter site.  On renders
            this removes most of the size-dependent side bias of small tags (see
            :func:`refine_corners_model`).
        bayer_pattern : str, optional
            ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'``; required with ``mosaic``.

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
        if mosaic is not None:
            self._check_mosaic(mosaic, bayer_pattern, gray.shape)
        fine = encoded = gray  # what the edge fit samples
        raw = sites = None  # what the pattern fit samples, when not ``fine``
        if self._lut_u8 is not None:
            # segmentation on a uint8 linear image
            gray = cv2.LUT(gray, self._lut_u8)
        ids, corners, rejected = self._main(gray)
        found = [(i, c, False) for i, c in zip(ids, corners)]
        if self.second_pass and (self.params.model_decode
                                 or (self.params.upscale_small and int(self.params.upscale_factor) > 1)):
            found.extend(self._rescue_small(gray, rejected, [c for _, c, _ in found]))
        # the full-frame images of the corner refinement only when there is a marker to refine
        if found and self.params.corner_refinement == 'edge':
            if mosaic is not None:
                raw, sites, fine = self._linear_mosaic(mosaic, bayer_pattern, gray.shape)
            elif self._lut_f32 is not None:
                # the edge fit on float linear light, so the dark levels are not quantised (gamma 2.2
                # maps encoded 0..50 onto 0..5)
                fine = cv2.LUT(encoded, self._lut_f32)
        out = []
        for i, c, up in found:
            if self.params.corner_refinement == 'subpixel':
                c = self._subpixel(gray, c)
            if self.params.corner_refinement == 'edge':
                c = refine_corners_edge(fine, c, self.n_cells, iterations=self.params.edge_passes,
                                        min_contrast=self.params.min_edge_contrast)
                if 0 < _perimeter(c) / 4.0 <= float(self.params.model_refine_max_side_px):
                    c = self._model_refine(fine if raw is None else raw, c, int(i), sites)
            if self.params.edge_offset_px != 0.0:
                c = offset_quad(c, float(self.params.edge_offset_px))
            if not np.all(np.isfinite(c)):
                warnings.warn('marker %d: non-finite corners dropped' % i)
                continue
            out.append(Detection(id=int(i), corners=np.asarray(c, dtype=np.float64),
                                 perimeter_px=_perimeter(c), upscaled=up))
        return out

    @staticmethod
    def _check_mosaic(mosaic, pattern, shape):
        raw = np.asarray(mosaic)
        if raw.dtype != np.uint8 or raw.shape != tuple(shape):
            raise ValueError('mosaic must be uint8 of the grey image\'s shape %s, got %s %s'
                             % (tuple(shape), raw.dtype, raw.shape))
        if pattern not in BAYER_PATTERNS:
            raise ValueError('bayer_pattern must be one of %s with a mosaic, got %r'
                             % (', '.join(BAYER_PATTERNS), pattern))

    def _linear_mosaic(self, mosaic, pattern, shape):
        """Linearized raw samples (h, w) float32, their filter sites (h, w) and a linear demosaic (h, w)."""
        self._check_mosaic(mosaic, pattern, shape)
        raw = np.asarray(mosaic)
        gamma = float(self.params.camera_gamma)
        linear = cv2.LUT(raw, self._lut_f32) if self._lut_f32 is not None else raw.astype(np.float32)
        colour = demosaic_linear(raw, pattern, gamma, 'edge_aware')
        key = (raw.shape, pattern)
        sites = self._sites.get(key)
        if sites is None:  # the same for every image of a camera
            sites = bayer_channel_index(raw.shape, pattern)
            sites.flags.writeable = False
            self._sites = {key: sites}
        return linear, sites, cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)

    def _model_refine(self, image, corners, marker_id, sites=None):
        cells = self._cells.get(marker_id)
        if cells is None:
            cells = self._cells[marker_id] = marker_black_cells(self.dictionary, marker_id, self.n_cells)
        q, info = refine_corners_model(image, corners, cells, self.params.model_refine_margin_cells,
                                       min_contrast=self.params.min_edge_contrast, return_info=True,
                                       channels=sites)
        self.n_model_refined += int(info['accepted'])
        return q

    def _subpixel(self, gray, corners):
        side = _perimeter(corners) / 4.0
        cell = side / self.n_cells
        # half-window about half a bit cell: inside the black border, away from the data bits
        win = int(max(1, min(int(self.params.corner_refinement_win_size), round(0.5 * cell))))
        c = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER,
                int(self.params.corner_refinement_max_iterations),
                float(self.params.corner_refinement_min_accuracy))
        try:
            cv2.cornerSubPix(gray, c, (win, win), (-1, -1), crit)
        except cv2.error:
            return corners
        out = c.reshape(4, 2).astype(np.float64)
        if not np.all(np.isfinite(out)) or np.abs(out - corners).max() > max(1.0, cell):
            return corners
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
            lengths = np.linalg.norm(cand - cand[_NEXT], axis=1)
            if lengths.min() < 0.25 * lengths.max():  # a bar, not a square seen at <= 75 deg
                continue
            if any(np.linalg.norm(centre - t) < 0.3 * max(side, sd) for t, sd in zip(taken, sides)):
                continue
            # a marker has a dark border inside the quad and a bright margin outside: skip other quads
            if _border_contrast(gray, cand, self.n_cells) < 2.0 * self.params.min_edge_contrast:
                self.n_skipped_candidates += 1
                continue
            if self.params.model_decode and side <= self.params.model_decode_max_side_px:
                got = decode_quad_model(gray, cand, self.dictionary, self.n_cells,
                                        self.params.error_correction_rate,
                                        border_error_rate=self.params.max_erroneous_bits_in_border_rate,
                                        min_contrast=2.0 * self.params.min_edge_contrast)
                if got is not None:
                    out.append((got[0], got[1], True))
                    taken.append(got[1].mean(axis=0))
                    sides.append(side)
                    self.n_model_decoded += 1
                    continue
            if not self.params.upscale_small or int(self.params.upscale_factor) <= 1:
                continue
            m = int(np.ceil(self.params.upscale_margin * side)) + 2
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
