# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The paper's focal-length refinement from fiducials at known separations.

Adjusts the focal length (and optionally the *effective* marker size that segmentation produces) by
least squares so that measured inter-fiducial distances match the true ones.  This absorbs what a board
calibration cannot see: the fiducial detector's own boundary bias.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
from scipy.optimize import least_squares

from dynarray_ros.calibration import CalibrationError
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.marker_pose import estimate_marker_pose, marker_object_points
from dynarray_ros.vision.marker_quad import offset_quad

# least-squares settings of the refinement: finite-difference step (relative), tolerances, and the
# parameter scales (the multipliers move by about 1e-2, the edge offset by about 0.1 px)
DIFF_STEP = 1e-5
LSQ_TOLERANCE = 1e-12
MULTIPLIER_SCALE = 1e-2
EDGE_OFFSET_SCALE_PX = 0.1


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


def _ippe_centre(normalized, object_points):
    """Marker centre (3,) m by OpenCV's IPPE_SQUARE on undistorted corners (4, 2), the lower-error solution.

    None when IPPE finds no solution; cv2.error propagates.
    """
    n, _, tvecs, errs = cv2.solvePnPGeneric(object_points, normalized.reshape(4, 1, 2), np.eye(3), None,
                                            flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not n:
        return None
    k = int(np.argmin(np.asarray(errs).reshape(-1))) if errs is not None and len(errs) else 0
    return np.asarray(tvecs[k], dtype=np.float64).reshape(3)


def _fast_centre(corners_px, camera, marker_size):
    """Marker centre (3,) m from corners (4, 2) px by IPPE_SQUARE (see :func:`_ippe_centre`)."""
    xn = camera.undistort_points(np.asarray(corners_px, dtype=np.float64).reshape(4, 2))
    return _ippe_centre(xn, marker_object_points(marker_size))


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
        loop) instead of :func:`~dynarray_ros.vision.marker_pose.estimate_marker_pose` (what the localizer
        runs).

    Returns
    -------
    dict[int, ndarray (3,)]
        Ids whose pose estimation failed are left out.

    """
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
        obj = marker_object_points(marker_size)
        centres = np.full((len(self.quads), 3), np.nan)
        for i, q in enumerate(xn):
            try:
                centre = _ippe_centre(q, obj)
            except cv2.error:
                continue
            if centre is not None:
                centres[i] = centre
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
    if focal_prior_std is not None and not focal_prior_std > 0:
        raise CalibrationError(f'focal_prior_std must be > 0, got {focal_prior_std}')
    views, before, labels, missing = _measurable_pairs(views, camera, marker_size, edge_offset_px)
    names = ['focal'] + (['size'] if fit_marker_size else []) + (['edge'] if fit_edge_offset else [])
    if before.size < len(names):
        raise CalibrationError(f'{before.size} usable fiducial pairs; need at least {len(names)} '
                               f'({missing} pairs had an undetected marker)')
    problem = _FocalProblem(_FastPairErrors(views, labels), camera, marker_size, names, edge_offset_px)
    x0, options = _start_and_options(names, edge_offset_px, max_scale_change, max_edge_offset_px)
    # with a prior, its residual row is there from the start, weighted 0 in the first fit
    first_weight = None if focal_prior_std is None else 0.0
    sol = least_squares(problem.residuals, x0, kwargs={'prior_weight': first_weight}, **options)
    sigma2 = float(np.sum(sol.fun[:before.size] ** 2)) / max(before.size - len(names), 1)
    if focal_prior_std is not None:
        # chi^2 = sum (e / sigma_e)^2 + ((s_f - 1) / prior)^2, scaled by sigma_e^2 to stay in metres
        weight = math.sqrt(sigma2) / float(focal_prior_std)
        sol = least_squares(problem.residuals, sol.x, kwargs={'prior_weight': weight}, **options)
    std = dict(zip(names, _parameter_stds(sol.jac, sigma2)))
    s_f, s_m, delta = problem.unpack(sol.x)
    refined = scaled_camera(camera, s_f)
    after, _, _ = pair_distance_errors(views, refined, marker_size * s_m, delta)
    return FocalRefinement(camera=refined, marker_size=marker_size * s_m, edge_offset_px=float(delta),
                           focal_scale=float(s_f), size_scale=float(s_m),
                           focal_scale_std=float(std['focal']), size_scale_std=float(std.get('size', 0.0)),
                           edge_offset_std_px=float(std.get('edge', 0.0)),
                           errors_before=before, errors_after=after, labels=labels, n_missing=missing)


def _start_and_options(names, edge_offset_px, max_scale_change, max_edge_offset_px):
    """Start vector of the parameters ``names`` and the least_squares options (bounds, scales, tolerances)."""
    x0 = np.array([{'focal': 1.0, 'size': 1.0, 'edge': edge_offset_px}[n] for n in names])
    lo = np.array([1.0 - max_scale_change if n != 'edge' else -max_edge_offset_px for n in names])
    hi = np.array([1.0 + max_scale_change if n != 'edge' else max_edge_offset_px for n in names])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    scale = np.array([MULTIPLIER_SCALE if n != 'edge' else EDGE_OFFSET_SCALE_PX for n in names])
    return x0, dict(bounds=(lo, hi), diff_step=DIFF_STEP, x_scale=scale, xtol=LSQ_TOLERANCE,
                    ftol=LSQ_TOLERANCE)


def _parameter_stds(jac, sigma2):
    """One-sigma uncertainties (k,) of the parameters from the Jacobian (n, k) and the residual variance."""
    try:
        return np.sqrt(np.clip(np.diag(np.linalg.inv(jac.T @ jac) * sigma2), 0, None))
    except np.linalg.LinAlgError:
        return np.full(jac.shape[1], np.inf)


def _measurable_pairs(views, camera, marker_size, edge_offset_px):
    """
    Restrict the views to the pairs both pose solvers can measure, with their errors.

    Returns ``(views, errors (n,) m, labels, n_missing)``: the least-squares loop uses the fast solver on
    the pairs the full one could measure; pairs only the full one measures count as missing.
    """
    before, labels, missing = pair_distance_errors(views, camera, marker_size, edge_offset_px)
    _, fast_labels, _ = pair_distance_errors(views, camera, marker_size, edge_offset_px, True)
    if fast_labels != labels:
        keep = set(labels) & set(fast_labels)
        views = [FiducialPairView(v.corners, [p for p in v.pairs if f'{v.label}:{p[0]}-{p[1]}' in keep],
                                  v.label) for v in views]
        dropped = len(labels) - len(keep)
        before, labels, missing = pair_distance_errors(views, camera, marker_size, edge_offset_px)
        missing += dropped
    return views, before, labels, missing


class _FocalProblem:
    """Pair-distance residuals (m) over the fitted parameters ``names`` (focal, size, edge)."""

    def __init__(self, errors, camera, marker_size, names, edge_offset_px):
        self.errors = errors
        self.camera = camera
        self.marker_size = marker_size
        self.names = names
        self.edge_offset_px = edge_offset_px

    def unpack(self, p):
        """Focal multiplier, size multiplier and edge offset (px) of the parameter vector ``p``."""
        v = dict(zip(self.names, p))
        return v['focal'], v.get('size', 1.0), v.get('edge', self.edge_offset_px)

    def residuals(self, p, prior_weight=None):
        """Pair errors (n,) m at ``p``, then ``prior_weight (s_f - 1)`` unless the weight is None."""
        s_f, s_m, delta = self.unpack(p)
        e = self.errors(scaled_camera(self.camera, s_f), self.marker_size * s_m, delta)
        if prior_weight is not None:
            e = np.append(e, prior_weight * (s_f - 1.0))
        return e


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
