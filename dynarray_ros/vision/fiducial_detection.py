# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Square fiducial markers (ArUco / AprilTag dictionaries) in a grey image.

:class:`FiducialDetector` wraps OpenCV's ArUco module (4.6 ``detectMarkers`` API through 5.x
``ArucoDetector``) and adds two things that matter for microphone localization:

* **recall on small tags**: candidate squares that OpenCV segments but fails to decode (typical below about
  20 px side, 2 px per bit) are decoded again by a bit-cell model fit (:mod:`.marker_decoding`) or in an
  upscaled crop;
* **unbiased corners** (refinement ``'edge'``, the default): the edge fit (:mod:`.corner_refinement`), then
  on small markers the pattern fit (:mod:`.pattern_fit`).

In an image sequence (``detect(..., tracked_ids=...)``) a static tracked marker keeps its last pattern fit's
correction on its new edge fit, and failed second-pass candidates are not retried on every image (see
:meth:`FiducialDetector.detect`).

Its tunables are :class:`DetectorSettings` (array-file section ``tuning.detector``).  The dictionaries are
:mod:`.dictionaries`.  Pixel convention: OpenCV's, the centre of the top-left pixel is (0, 0).
"""

from dataclasses import dataclass
from typing import ClassVar
import warnings

import cv2
import numpy as np

from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable
from dynarray_ros.vision.corner_refinement import refine_corners_edge
from dynarray_ros.vision.dictionaries import get_dictionary, marker_black_cells, random_match_rate
from dynarray_ros.vision.image_encoding import (BAYER_PATTERNS, bayer_channel_index, demosaic_linear,
                                                linear_levels)
from dynarray_ros.vision.marker_decoding import border_contrast, decode_quad_model
from dynarray_ros.vision.marker_quad import NEXT_CORNER, offset_quad, quad_perimeter_px
from dynarray_ros.vision.pattern_fit import refine_corners_model

REFINEMENTS = ('none', 'subpixel', 'contour', 'apriltag', 'edge')
# 'subpixel' runs cv2.cornerSubPix here with a window scaled to the bit cell: OpenCV < 4.9 uses a fixed
# window that drags corners of small markers into their bits
_CV_REFINE = {'none': 'CORNER_REFINE_NONE', 'subpixel': 'CORNER_REFINE_NONE',
              'contour': 'CORNER_REFINE_CONTOUR', 'apriltag': 'CORNER_REFINE_APRILTAG',
              'edge': 'CORNER_REFINE_NONE'}
# OpenCV's CORNER_REFINE_APRILTAG returns corners in the AprilTag library's pixel convention, +0.5 px in x
# and y from every other ArUco method (mean error (+0.45, +0.46) px on exact renders)
APRILTAG_CORNER_OFFSET = -0.5
_CV_REFINE_VALUES = {'CORNER_REFINE_NONE': 0, 'CORNER_REFINE_SUBPIX': 1,
                     'CORNER_REFINE_CONTOUR': 2, 'CORNER_REFINE_APRILTAG': 3}

# an image with a side below this (px) holds no marker OpenCV could segment
MIN_IMAGE_SIDE_PX = 8
# second pass: candidates with a mean side below this are too small to hold a code, px
MIN_CANDIDATE_SIDE_PX = 3.0
# a candidate whose shortest side is below this fraction of its longest is a bar, not a square seen at
# <= 75 deg
MIN_SIDE_RATIO = 0.25
# a candidate whose centre lies within this many sides of a found marker's is that marker
SAME_MARKER_SIDES = 0.3
# a candidate's border contrast (dark border inside, bright margin outside) must reach this many times
# ``min_edge_contrast`` before it is decoded again, and so must the black/white levels its decode fits
BORDER_CONTRAST_FACTOR = 2.0
# extra pixels around an upscaled crop beyond ``upscale_margin`` sides
CROP_PAD_PX = 2
# a rejected candidate whose centre and mean side are within this of a failed one is the same, px (OpenCV's
# contour corners are whole pixels: a static candidate keeps them to about a pixel)
SAME_CANDIDATE_PX = 1.0


@dataclass(frozen=True)
class DetectorSettings:
    """
    Segmentation, decoding and corner-refinement settings of :class:`FiducialDetector`.

    The first group maps one-to-one onto OpenCV's ``DetectorParameters`` (same meaning, snake_case names);
    the defaults differ from OpenCV's where a measurement said so (see docs/fiducials.md).

    ``camera_gamma`` other than 1 is undone before detection: a uint8 lookup for segmentation and
    decoding, float linear light for the corner refinement (on a gamma-encoded blurred edge the half-way
    level lies on the dark side, ~0.3 px per side at 0.7 px blur).  ``model_refine_max_side_px`` bounds
    the markers that get the pattern fit (:func:`~dynarray_ros.vision.pattern_fit.refine_corners_model`),
    whose CPU time grows with the marker's pixel count (``bench/bench_mic_localizer.py``).
    """

    SECTION: ClassVar[str] = 'detector'

    adaptive_thresh_win_size_min: int = tunable(
        3, 'Smallest adaptive-threshold window (odd); smaller finds small tags next to dark clutter', 'px',
        lo=3, hi=255)
    adaptive_thresh_win_size_max: int = tunable(
        23, 'Largest adaptive-threshold window; larger finds larger / blurrier tags', 'px', lo=3, hi=255)
    adaptive_thresh_win_size_step: int = tunable(10, 'Step between the windows tried', 'px', lo=1, hi=255)
    adaptive_thresh_constant: float = tunable(
        7.0, 'Subtracted from the local mean before thresholding; lower finds low-contrast tags and more '
        'clutter', 'grey levels', lo=-255, hi=255)
    # OpenCV's contour search asserts a positive perimeter rate and a positive approximation accuracy
    min_marker_perimeter_rate: float = tunable(
        0.03, 'Smallest candidate perimeter relative to the larger image side (0.03 on 640 px: 5 px '
        'sides)', lo=OPEN_MARGIN, hi=4)
    max_marker_perimeter_rate: float = tunable(
        4.0, 'Largest candidate perimeter relative to the larger image side', lo=0, hi=8)
    polygonal_approx_accuracy_rate: float = tunable(
        0.03, 'Douglas-Peucker tolerance of the square fit, relative to the perimeter', lo=OPEN_MARGIN,
        hi=1)
    min_corner_distance_rate: float = tunable(
        0.05, 'Smallest side relative to the perimeter', lo=0, hi=1)
    perspective_remove_pixel_per_cell: int = tunable(
        8, 'Resolution of the rectified bit grid OpenCV decodes (OpenCV: 4; 8 decodes small tags better)',
        'px per cell', lo=1, hi=64)
    perspective_remove_ignored_margin_per_cell: float = tunable(
        0.13, 'Fraction of each bit cell ignored at its margin when decoding', lo=0, hi=0.5)
    max_erroneous_bits_in_border_rate: float = tunable(
        0.35, 'Fraction of border bits allowed to read white', lo=0, hi=1)
    error_correction_rate: float = tunable(
        0.6, 'Fraction of the dictionary\'s correctable bits accepted; higher raises recall and false ids',
        lo=0, hi=1)
    corner_refinement: str = tunable(
        'edge', 'Corner refinement: OpenCV\'s none / subpixel / contour / apriltag, or edge (unbiased edge '
        'fit, then the pattern fit on small markers)', choices=REFINEMENTS)
    corner_refinement_win_size: int = tunable(
        5, 'Largest half window of subpixel (half a bit cell when smaller)', 'px', lo=1, hi=50)
    corner_refinement_max_iterations: int = tunable(
        30, 'Iterations of the OpenCV refinements', lo=1, hi=1000)
    corner_refinement_min_accuracy: float = tunable(
        0.1, 'Convergence threshold of the OpenCV refinements', 'px', lo=0, hi=10)
    second_pass_max_match_rate: float = tunable(
        0.01, 'The second pass (model decode, upscaled crops) runs only for dictionaries in which a random '
        'pattern decodes with a probability below this (off for DICT_4X4_250/1000, APRILTAG_16h5)', lo=0,
        hi=1)
    model_decode: bool = tunable(
        True, 'Decode candidates OpenCV could not by fitting a blurred bit-cell model to their pixels')
    model_decode_max_side_px: float = tunable(
        32.0, 'Largest candidate (mean side) given to the model decode; larger ones only to the upscaled '
        'pass', 'px', lo=0, hi=1000)
    upscale_small: bool = tunable(
        True, 'Re-decode the remaining small candidates in an upscaled crop with OpenCV')
    upscale_factor: int = tunable(3, 'Upscaling factor of those crops', lo=1, hi=8)
    upscale_max_side_px: float = tunable(
        60.0, 'Only candidates with a mean side below this are decoded again (model or upscaled)', 'px',
        lo=0, hi=1000)
    upscale_margin: float = tunable(
        0.6, 'Context kept around a re-decoded candidate (its white quiet zone must be inside)', 'sides',
        lo=0, hi=5)
    detect_inverted_marker: bool = tunable(False, 'Also accept white-on-black markers')
    min_edge_contrast: float = tunable(
        8.0, 'Smallest black/white difference of an edge profile of the edge fit', 'grey levels', lo=0,
        hi=255)
    edge_passes: int = tunable(
        2, 'Line-fit passes of the edge fit (each re-centres the profiles on the corners before)', lo=1,
        hi=10)
    model_refine_max_side_px: float = tunable(
        80.0, 'With edge: markers up to this mean side get the pattern fit of their corners (0: off)',
        'px', lo=0, hi=1000)
    model_refine_margin_cells: float = tunable(
        0.5, 'White quiet zone the pattern fit uses (the print must have at least this much)', 'cells',
        lo=0, hi=2)
    camera_gamma: float = tunable(
        1.0, 'Encoding gamma of the camera (output = linear ** (1 / gamma)), undone before detection: 1 '
        'for a linear camera, about 2.2 for sRGB-like output', lo=0.2, hi=5)
    edge_offset_px: float = tunable(
        0.0, 'Outward shift of every side of the refined quad, as fitted by calibrate_camera '
        'refine-focal --fit-edge-offset for this detector', 'px', lo=-3, hi=3)
    static_shift_px: float = tunable(
        0.15, 'Image sequences: a tracked marker whose edge-fit corners moved at most this far since its '
        'last pattern fit keeps that fit\'s correction instead of a new pattern fit (0: always fit)', 'px',
        lo=0, hi=2)
    static_max_frames: int = tunable(
        30, 'Image sequences: a static marker gets a new pattern fit at least every this many images',
        lo=1, hi=10000)
    rescue_retry_frames: int = tunable(
        15, 'Image sequences: a rejected candidate the second pass refused or failed to decode is tried '
        'again at the same place only after this many images (1: every image)', lo=1, hi=10000)

    def __post_init__(self):
        """Check every field against its declaration, then that each minimum is below its maximum."""
        check_settings(self)
        if self.adaptive_thresh_win_size_max < self.adaptive_thresh_win_size_min:
            raise ValueError(f'adaptive_thresh_win_size_max must be >= adaptive_thresh_win_size_min, got '
                             f'{self.adaptive_thresh_win_size_max} < {self.adaptive_thresh_win_size_min}')
        if not self.min_marker_perimeter_rate < self.max_marker_perimeter_rate:
            raise ValueError(f'max_marker_perimeter_rate must be above min_marker_perimeter_rate, got '
                             f'{self.max_marker_perimeter_rate:g} <= {self.min_marker_perimeter_rate:g}')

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
    static : bool
        True when the corners are this image's edge fit plus the correction of the marker's last pattern
        fit (a tracked marker that has not moved, see :meth:`FiducialDetector.detect`).

    """

    id: int
    corners: np.ndarray
    perimeter_px: float
    upscaled: bool = False
    static: bool = False


@dataclass
class _PatternFit:
    """
    The last pattern fit of a marker in an image sequence.

    ``edge`` are its edge-fit corners (4, 2) px, ``correction`` the pattern fit's moves from them (4, 2)
    px, ``frame`` the image count, ``sigma`` the fitted blur, px (NaN when the fit was not accepted),
    ``seen`` the last image count the marker's corners came from it (the fit's or a static one).
    """

    edge: np.ndarray
    correction: np.ndarray
    frame: int
    sigma: float = float('nan')
    seen: int = -1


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


class FiducialDetector:
    """
    Detect markers of one predefined dictionary.

    Parameters
    ----------
    dictionary_name : str
        Any OpenCV predefined dictionary, e.g. ``'DICT_4X4_50'``, ``'DICT_APRILTAG_36h11'``,
        ``'DICT_ARUCO_ORIGINAL'`` (case-insensitive).  Unknown names raise ``ValueError`` listing the valid
        ones.
    settings : DetectorSettings, optional
        Segmentation / refinement settings; the measured defaults when omitted.

    """

    def __init__(self, dictionary_name='DICT_4X4_50', settings=None):
        self.dictionary_name = str(dictionary_name)
        self.dictionary = get_dictionary(dictionary_name)
        self.settings = settings if settings is not None else DetectorSettings()
        if not isinstance(self.settings, DetectorSettings):
            raise TypeError('settings must be DetectorSettings, got %s' % type(self.settings).__name__)
        s = self.settings
        marker_size = int(getattr(self.dictionary, 'markerSize', 0) or 0)
        if marker_size <= 0:
            raise ValueError('dictionary %s reports no marker size' % dictionary_name)
        self.n_cells = marker_size + 2  # one black border cell on each side
        april = s.corner_refinement == 'apriltag'
        self._main = _OpenCVAruco(self.dictionary, s.to_opencv(),
                                  corner_offset=APRILTAG_CORNER_OFFSET if april else 0.0)
        # AprilTag-style quad fitting decodes the upscaled crops of small tags most often
        self._crop = _OpenCVAruco(self.dictionary, s.to_opencv(refinement='apriltag'),
                                  corner_offset=APRILTAG_CORNER_OFFSET)
        self.n_upscaled = 0
        self.n_skipped_candidates = 0
        self.n_model_decoded = 0
        self.n_model_refined = 0
        self.n_static = 0
        self.n_rescue_skipped = 0
        self._cells = {}
        self._sites = {}
        # image sequences (detect with tracked_ids): the image count, each marker's last pattern fit and
        # the rejected candidates the second pass failed on, [(centre (2,) px, side px, image)]
        self._frame = 0
        self._fits = {}
        self._failed = []
        self.random_match_rate = random_match_rate(self.dictionary, s.error_correction_rate)
        # a second pass tries ~10 more quads per image; only where a random pattern rarely decodes
        self.second_pass = self.random_match_rate <= s.second_pass_max_match_rate
        gamma = float(s.camera_gamma)
        if gamma != 1.0:
            linear = linear_levels(gamma)
            self._lut_u8 = np.clip(np.rint(linear), 0, 255).astype(np.uint8)
            self._lut_f32 = linear.astype(np.float32)
        else:
            self._lut_u8 = self._lut_f32 = None

    def detect(self, gray, mosaic=None, bayer_pattern=None, tracked_ids=None):
        """
        Find markers.

        Every image gets OpenCV's segmentation and decoding of the whole frame, the second pass and the
        edge fit of every marker.  With ``tracked_ids`` (the images are a sequence from one camera), what
        earlier images fitted is used: a marker of ``tracked_ids`` seen once in this image whose
        edge-fit corners are within ``static_shift_px`` of those of its last pattern fit, made at most
        ``static_max_frames - 1`` images ago, gets that fit's correction (pattern - edge corners) added
        to this image's edge fit instead of a new pattern fit (``Detection.static``); a marker of
        ``tracked_ids`` that moved gets the pattern fit started from the correction and blur in use in the
        image before (fewer evaluations, the same corners to about 1e-3 px); and a rejected
        candidate at the place (within a pixel) where the second pass failed less than
        ``rescue_retry_frames`` images ago is not decoded again.

        Parameters
        ----------
        gray : ndarray, shape (h, w), uint8
            Grey image as the camera encoded it (convert colour / Bayer first, e.g. with
            ``image_encoding.decode_image``); ``settings.camera_gamma`` is undone here.
        mosaic : ndarray, shape (h, w), uint8, optional
            The raw Bayer samples ``gray`` was demosaiced from (``DecodedImage.mosaic``).  Segmentation
            and decoding still use ``gray``; the corners are then refined without the camera's demosaic:
            the edge fit on a demosaic of the linearized mosaic (:func:`image_encoding.demosaic_linear`),
            the pattern fit on the linearized raw samples with levels per colour filter site (this
            removes most of the size-dependent side bias of small tags, see
            :func:`~dynarray_ros.vision.pattern_fit.refine_corners_model`).
        bayer_pattern : str, optional
            ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'``; required with ``mosaic``.
        tracked_ids : collection of int, optional
            Ids whose last pattern fit may be reused (the caller's static, certain tracks); None: the
            images are unrelated, every one gets the whole pipeline.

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
        if min(gray.shape) < MIN_IMAGE_SIDE_PX:
            return []
        if mosaic is not None:
            self._check_mosaic(mosaic, bayer_pattern, gray.shape)
        encoded = gray
        if self._lut_u8 is not None:
            # segmentation on a uint8 linear image
            gray = cv2.LUT(gray, self._lut_u8)
        sequence = tracked_ids is not None
        self._frame += int(sequence)
        found = self._find(gray, sequence)
        fine = encoded  # what the edge fit samples
        raw = sites = None  # what the pattern fit samples, when not ``fine``
        # the full-frame images of the corner refinement only when there is a marker to refine
        if found and self.settings.corner_refinement == 'edge':
            if mosaic is not None:
                raw, sites, fine = self._linear_mosaic(mosaic, bayer_pattern, gray.shape)
            elif self._lut_f32 is not None:
                # the edge fit on float linear light, so the dark levels are not quantised (gamma 2.2
                # maps encoded 0..50 onto 0..5)
                fine = cv2.LUT(encoded, self._lut_f32)
        seen = [int(i) for i, _, _ in found]
        reusable = set() if not sequence else {i for i in tracked_ids if seen.count(int(i)) == 1}
        out = []
        for i, c, up in found:
            c, static = self._refine(gray, fine, raw, sites, c, int(i), sequence, int(i) in reusable)
            if not np.all(np.isfinite(c)):
                warnings.warn('marker %d: non-finite corners dropped' % i)
                continue
            out.append(Detection(id=int(i), corners=np.asarray(c, dtype=np.float64),
                                 perimeter_px=quad_perimeter_px(c), upscaled=up, static=static))
        return out

    def _find(self, gray, sequence=False):
        """Decode markers with OpenCV, then the second pass: list of ``(id, corners (4, 2) px, upscaled)``."""
        s = self.settings
        ids, corners, rejected = self._main(gray)
        found = [(i, c, False) for i, c in zip(ids, corners)]
        if self.second_pass and (s.model_decode or (s.upscale_small and int(s.upscale_factor) > 1)):
            found.extend(self._rescue_small(gray, rejected, [c for _, c, _ in found], sequence))
        return found

    def _refine(self, gray, fine, raw, sites, corners, marker_id, sequence=False, reusable=False):
        """
        Refine one marker's corners as the settings say (``fine``: edge-fit image, ``raw``: pattern).

        Returns the corners (4, 2) px and whether they reuse the last pattern fit (``Detection.static``).
        """
        s = self.settings
        c = corners
        static = False
        if s.corner_refinement == 'subpixel':
            c = self._subpixel(gray, c)
        if s.corner_refinement == 'edge':
            still = self._static_corners(fine, marker_id) if reusable else None
            if still is not None:
                c, static = still, True
            else:
                c = refine_corners_edge(fine, c, self.n_cells, iterations=s.edge_passes,
                                        min_contrast=s.min_edge_contrast)
                if 0 < quad_perimeter_px(c) / 4.0 <= float(s.model_refine_max_side_px):
                    last = self._fits.get(marker_id) if reusable else None
                    if last is not None and (last.seen != self._frame - 1 or not np.isfinite(last.sigma)):
                        last = None   # only an accepted fit in use in the image before starts this one
                    q, sigma = self._model_refine(fine if raw is None else raw, c, marker_id, sites, last)
                    if sequence:
                        self._fits[marker_id] = _PatternFit(c.copy(), q - c, self._frame, sigma, self._frame)
                    c = q
        if s.edge_offset_px != 0.0:
            c = offset_quad(c, float(s.edge_offset_px))
        return c, static

    def _static_corners(self, fine, marker_id):
        """
        Return a static marker's corners (4, 2) px from its last pattern fit, or None (moved, too old, none).

        One edge-fit pass starts at the last fit's edge corners (converged when the marker has not
        moved); within ``static_shift_px`` of them, the fit's correction is added.
        """
        s = self.settings
        last = self._fits.get(marker_id)
        if last is None or s.static_shift_px <= 0 or self._frame - last.frame >= int(s.static_max_frames):
            return None
        edge = refine_corners_edge(fine, last.edge, self.n_cells, iterations=1,
                                   min_contrast=s.min_edge_contrast)
        # the edge fit returns its start unchanged when it fails
        if np.array_equal(edge, last.edge) or float(np.abs(edge - last.edge).max()) > s.static_shift_px:
            return None
        self.n_static += 1
        last.seen = self._frame
        return edge + last.correction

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
        gamma = float(self.settings.camera_gamma)
        linear = cv2.LUT(raw, self._lut_f32) if self._lut_f32 is not None else raw.astype(np.float32)
        colour = demosaic_linear(raw, pattern, gamma, 'edge_aware')
        key = (raw.shape, pattern)
        sites = self._sites.get(key)
        if sites is None:  # the same for every image of a camera
            sites = bayer_channel_index(raw.shape, pattern)
            sites.flags.writeable = False
            self._sites = {key: sites}
        return linear, sites, cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)

    def _model_refine(self, image, corners, marker_id, sites=None, last=None):
        """Pattern-fit corners (4, 2) px and the fitted blur, px (NaN when not accepted).

        ``last`` (_PatternFit of the image before) starts the fit at its correction and blur.
        """
        cells = self._cells.get(marker_id)
        if cells is None:
            cells = self._cells[marker_id] = marker_black_cells(self.dictionary, marker_id, self.n_cells)
        warm = {} if last is None else dict(start_moves=last.correction, sigma0_px=last.sigma)
        q, info = refine_corners_model(image, corners, cells, self.settings.model_refine_margin_cells,
                                       min_contrast=self.settings.min_edge_contrast, return_info=True,
                                       channels=sites, **warm)
        self.n_model_refined += int(info['accepted'])
        return q, (info['sigma'] if info['accepted'] else float('nan'))

    def _subpixel(self, gray, corners):
        s = self.settings
        side = quad_perimeter_px(corners) / 4.0
        cell = side / self.n_cells
        # half-window about half a bit cell: inside the black border, away from the data bits
        win = int(max(1, min(int(s.corner_refinement_win_size), round(0.5 * cell))))
        c = np.ascontiguousarray(corners, dtype=np.float32).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER,
                int(s.corner_refinement_max_iterations), float(s.corner_refinement_min_accuracy))
        try:
            cv2.cornerSubPix(gray, c, (win, win), (-1, -1), crit)
        except cv2.error:
            return corners
        out = c.reshape(4, 2).astype(np.float64)
        # a move beyond a bit cell (or 1 px) left the corner
        if not np.all(np.isfinite(out)) or np.abs(out - corners).max() > max(1.0, cell):
            return corners
        return out

    def _rescue_small(self, gray, rejected, accepted, sequence=False):
        """Second pass over OpenCV's rejected candidates: ``(id, corners, True)`` of those that decode."""
        s = self.settings
        taken = [c.mean(axis=0) for c in accepted]
        sides = [quad_perimeter_px(c) / 4.0 for c in accepted]
        retry = int(s.rescue_retry_frames)
        self._failed = [f for f in self._failed if sequence and self._frame - f[2] < retry]
        out = []
        for cand in rejected:
            side = quad_perimeter_px(cand) / 4.0
            centre = cand.mean(axis=0)
            if not self._plausible(cand, side, centre, taken, sides):
                continue
            if any(abs(side - f[1]) <= SAME_CANDIDATE_PX and np.abs(centre - f[0]).max() <= SAME_CANDIDATE_PX
                   for f in self._failed):
                self.n_rescue_skipped += 1
                continue
            if not self._bordered(gray, cand):
                if sequence:
                    self._failed.append((centre, side, self._frame))
                continue
            got = None
            if s.model_decode and side <= s.model_decode_max_side_px:
                got = decode_quad_model(gray, cand, self.dictionary, self.n_cells, s.error_correction_rate,
                                        border_error_rate=s.max_erroneous_bits_in_border_rate,
                                        min_contrast=BORDER_CONTRAST_FACTOR * s.min_edge_contrast)
                if got is not None:
                    self.n_model_decoded += 1
            if got is None and s.upscale_small and int(s.upscale_factor) > 1:
                got = self._decode_upscaled(gray, cand, side, centre)
                if got is not None:
                    self.n_upscaled += 1
            if got is not None:
                out.append((got[0], got[1], True))
                taken.append(got[1].mean(axis=0))
                sides.append(side)
            elif sequence:
                self._failed.append((centre, side, self._frame))
        return out

    def _plausible(self, cand, side, centre, taken, sides):
        """Whether a rejected candidate (4, 2) px has the size and shape of a small marker not found yet."""
        if side > self.settings.upscale_max_side_px or side < MIN_CANDIDATE_SIDE_PX:
            return False
        lengths = np.linalg.norm(cand - cand[NEXT_CORNER], axis=1)
        if lengths.min() < MIN_SIDE_RATIO * lengths.max():
            return False
        return not any(np.linalg.norm(centre - t) < SAME_MARKER_SIDES * max(side, sd)
                       for t, sd in zip(taken, sides))

    def _bordered(self, gray, cand):
        """Whether a candidate (4, 2) px has a dark border inside and a bright margin outside, as a marker."""
        min_contrast = BORDER_CONTRAST_FACTOR * self.settings.min_edge_contrast
        if border_contrast(gray, cand, self.n_cells) < min_contrast:
            self.n_skipped_candidates += 1
            return False
        return True

    def _decode_upscaled(self, gray, cand, side, centre):
        """Decode a candidate (4, 2) px with OpenCV in an upscaled crop: (id, corners) or None."""
        h, w = gray.shape
        f = int(self.settings.upscale_factor)
        m = int(np.ceil(self.settings.upscale_margin * side)) + CROP_PAD_PX
        x0, y0 = max(int(cand[:, 0].min()) - m, 0), max(int(cand[:, 1].min()) - m, 0)
        x1, y1 = min(int(cand[:, 0].max()) + m + 1, w), min(int(cand[:, 1].max()) + m + 1, h)
        crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=f, fy=f, interpolation=cv2.INTER_CUBIC)
        ids, corners, _ = self._crop(crop)
        best = None
        for i, c in zip(ids, corners):
            c = (c + 0.5) / f - 0.5 + np.array([x0, y0], dtype=np.float64)
            dist = float(np.linalg.norm(c.mean(axis=0) - centre))
            if dist < SAME_MARKER_SIDES * side and (best is None or dist < best[0]):
                best = (dist, i, c)
        return None if best is None else (best[1], best[2])
