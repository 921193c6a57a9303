# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Pose of a square marker from its four image corners, with ambiguity resolution and covariance.

Marker frame: origin at the centre of the black square, x right, y up, z out of the printed face; the
corners in OpenCV order are (-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0) (OpenCV's
IPPE_SQUARE convention).  Poses map marker-frame points into the camera optical frame:
``p_cam = rotation @ p_marker + translation``.

Method: the corners are undistorted (any CameraModel distortion), the planar-square PnP is solved with
IPPE_SQUARE, which returns both solutions of the planar ambiguity, both are refined by Gauss-Newton on the
*distorted pixel* reprojection error, and the one with the lower error is kept (or, when the two explain
the corners about equally well given the corner noise, the one closer to a previous pose).  The covariance
propagates isotropic corner noise through the reprojection Jacobian, ``sigma^2 (J^T J)^-1``, and is widened
to the second moment of both solutions about the chosen one, weighted by the alternative's posterior
probability (likelihood of its residuals, and the temporal prior when a previous pose is given).

:class:`MarkerPoseSettings` (array-file section ``tuning.marker_pose``) holds the corner noise and the
calibration uncertainty the microphone localizer adds to every position.
"""

from dataclasses import dataclass
from typing import ClassVar, Optional, Tuple

import cv2
import numpy as np

from dynarray_ros.core.geometry import Transform
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

# the data leave the planar ambiguity open when the worse solution keeps this much likelihood weight
AMBIGUITY_WEIGHT = 0.05
# prior probability that a marker kept its orientation since the previous image
TEMPORAL_PRIOR = 0.9
# two refined solutions closer than this (rad) are the same pose
SAME_SOLUTION_RAD = 1e-6
# the residuals demand a larger corner noise than the assumed one beyond this many times it
RESIDUAL_SIGMA_FACTOR = 2.0
# Levenberg-Marquardt of the pixel error: start damping, its floor, damping increases tried per step,
# and convergence (largest step, rad or m; relative cost decrease)
LM_DAMPING = 1e-3
LM_MIN_DAMPING = 1e-9
LM_TRIES = 8
LM_MIN_STEP = 1e-10
LM_MIN_DECREASE = 1e-14
# Levenberg-Marquardt steps from a pose whose corners were within a fraction of a pixel of these: the
# damped first step leaves ~1 % of the move (a few um at 2 m), the second ~1e-8 m of the converged pose
RESTART_ITERATIONS = 2
# covariance of a pose the corners do not determine (singular information): rotation and translation
# unknown (pi^2 rad^2, 1e6 m^2)
UNDETERMINED_COVARIANCE = np.diag([np.pi ** 2] * 3 + [1e6] * 3)


@dataclass(frozen=True)
class MarkerPoseSettings:
    """
    Noise behind a marker-based microphone position: corner noise and the camera calibration's uncertainty.

    ``corner_sigma_px`` goes into :func:`estimate_marker_pose`; the intrinsics uncertainty is added to the
    camera-frame position covariance (``uncertainty.intrinsics_point_covariance``).  A single number for
    ``principal_point_std_px`` is taken for both cx and cy.
    """

    SECTION: ClassVar[str] = 'marker_pose'

    corner_sigma_px: float = tunable(0.3, 'Marker corner noise assumed for the pose covariance', 'px',
                                     lo=0.01, hi=20)
    # below one half: the added depth error z e is first order, no model of a focal length 50 % off
    focal_rel_std: float = tunable(
        0.002, 'One-sigma relative focal-length uncertainty of the calibration (0.002 = 0.2 %; '
        'FocalRefinement.focal_scale_std), added to the position covariance; 0: exact', lo=0,
        hi=0.5 - OPEN_MARGIN)
    principal_point_std_px: Tuple[float, float] = tunable(
        (0.5, 0.5), 'One-sigma principal-point uncertainty (cx, cy) of the calibration '
        '(IntrinsicCalibration.intrinsic_std), added to the position covariance; 0: exact', 'px',
        lo=0, hi=200)

    def __post_init__(self):
        """Take one principal-point sigma (a number, or one value in a list or array) as (s, s); check."""
        object.__setattr__(self, 'principal_point_std_px', _per_axis(self.principal_point_std_px))
        check_settings(self)


def _per_axis(value):
    """``(value, value)`` for one number (or a one-element list / array), else ``value`` (array: tuple)."""
    if isinstance(value, np.ndarray):
        value = tuple(value.ravel().tolist())
    if isinstance(value, (list, tuple)) and len(value) == 1:
        value = value[0]
    return value if isinstance(value, (list, tuple)) else (value, value)


def marker_object_points(size):
    """Corners of a square of side ``size`` (m) in the marker frame, OpenCV order, shape (4, 3)."""
    h = 0.5 * float(size)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _exp_so3(w):
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


def _log_so3(R):
    return cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel()


def _rotation_steps(h):
    # exp(skew(d)) for d = +-h along x, y, z: (6,) list of (3, 3), in the Jacobian's column order
    out = []
    for k in range(3):
        for sgn in (1.0, -1.0):
            d = np.zeros(3)
            d[k] = sgn * h
            out.append(_exp_so3(d))
    return out


# rotation step of the central-difference Jacobian, rad, and its 6 rotations (the same for every pose);
# its translation step, relative to the distance (at least 1 m)
_ROTATION_STEP = 1e-6
_TRANSLATION_STEP = 1e-6
_ROTATION_STEPS = np.array(_rotation_steps(_ROTATION_STEP))            # (6, 3, 3)
# unit translation steps +-x, +-y, +-z in the Jacobian's column order (6, 3)
_TRANSLATION_SIGNS = np.repeat(np.eye(3), 2, axis=0) * np.tile([1.0, -1.0], 3)[:, None]


@dataclass
class PoseSolution:
    """
    One candidate pose (camera <- marker).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
    translation : ndarray, shape (3,)
        Metres.
    reprojection_error : float
        RMS corner reprojection error, px.
    covariance : ndarray, shape (6, 6)
        Of [rotation perturbation (rad), translation (m)], see MarkerPose.

    """

    rotation: np.ndarray
    translation: np.ndarray
    reprojection_error: float
    covariance: np.ndarray


@dataclass
class MarkerPose:
    """
    Estimated marker pose (camera optical frame <- marker frame).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
    translation : ndarray, shape (3,)
        Marker centre in the camera frame, m.
    covariance : ndarray, shape (6, 6)
        Covariance of [delta (rad, 3), translation (m, 3)], where the true rotation is
        ``expm(skew(delta)) @ rotation`` (a small rotation about camera-frame axes).  Includes the
        widening for an unresolved ambiguity.
    reprojection_error : float
        RMS corner reprojection error of the chosen solution, px.
    ambiguity_ratio : float
        min/max of the two solutions' reprojection errors, in [0, 1]: near 0 the data decide, near 1
        they cannot tell the two poses apart (frontal or small markers).
    alternative : PoseSolution or None
        The other IPPE solution (refined), when it exists.
    alternative_weight : float
        Probability (0..1) given to the alternative when widening the covariance.
    size : float
        Marker side used, m.
    sigma_px : float
        Corner noise used for the covariance (the given one, or the larger one the residuals require).

    """

    rotation: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    reprojection_error: float
    ambiguity_ratio: float
    alternative: Optional[PoseSolution]
    alternative_weight: float
    size: float
    sigma_px: float
    chosen_covariance: np.ndarray = None

    @property
    def transform(self):
        """The pose as a ``geometry.Transform`` (camera <- marker)."""
        return Transform(self.rotation, self.translation)

    @property
    def distance(self):
        """Distance of the marker centre from the camera centre, m."""
        return float(np.linalg.norm(self.translation))


def _as_camera(camera):
    if hasattr(camera, 'project') and hasattr(camera, 'undistort_points'):
        return camera
    from dynarray_ros.vision.camera_model import CameraModel
    if isinstance(camera, (tuple, list)) and len(camera) in (2, 3):
        K = np.asarray(camera[0], dtype=float).reshape(3, 3)
        D = camera[1]
        model = camera[2] if len(camera) == 3 else 'plumb_bob'
        w = max(int(round(2 * K[0, 2] + 1)), 1)
        h = max(int(round(2 * K[1, 2] + 1)), 1)
        return CameraModel(w, h, K, D, model)
    raise TypeError('camera must be a CameraModel or a (K, D[, distortion_model]) tuple, got %r' % (camera,))


class _Problem:
    """Pixel reprojection of the four corners as a function of a pose perturbation."""

    def __init__(self, camera, object_points, corners_px):
        self.camera = camera
        self.X = object_points
        self.uv = corners_px

    def project_many(self, rotations, translations):
        # (m, 3, 3), (m, 3) -> (m, 4, 2), one camera call for all perturbations
        pts = (np.einsum('mij,nj->mni', rotations, self.X) + translations[:, None, :]).reshape(-1, 3)
        return self.camera.project(pts).reshape(len(rotations), 4, 2)

    def residual(self, R, t):
        return (self.project_many(R[None], t[None])[0] - self.uv).ravel()

    def jacobian(self, R, t):
        """Jacobian d residual / d [delta, t], shape (8, 6), central differences."""
        ht = _TRANSLATION_STEP * max(1.0, float(np.linalg.norm(t)))
        # the rotation steps are the same every call; a translation step leaves R as it is
        Rs = np.empty((12, 3, 3))
        Rs[:6] = _ROTATION_STEPS @ R
        Rs[6:] = R
        ts = np.empty((12, 3))
        ts[:6] = t
        ts[6:] = t + _TRANSLATION_SIGNS * ht
        p = self.project_many(Rs, ts).reshape(6, 2, 8)
        J = (p[:, 0] - p[:, 1]) / np.array([_ROTATION_STEP] * 3 + [ht] * 3)[:, None] / 2.0
        return J.T

    def refine(self, R, t, iterations=15):
        """Levenberg-Marquardt on the pixel reprojection error; returns (R, t, residual)."""
        r = self.residual(R, t)
        if not np.isfinite(r).all():
            return R, t, r
        cost = float(r @ r)
        lam = LM_DAMPING
        for _ in range(iterations):
            J = self.jacobian(R, t)
            if not np.isfinite(J).all():
                break
            A = J.T @ J
            g = J.T @ r
            dA = A.diagonal() + 1e-12
            improved = False
            for _ in range(LM_TRIES):
                # A + lam diag(diag(A) + 1e-12), adding to the diagonal only
                M = A.copy()
                M.flat[::7] += lam * dA
                try:
                    step = -np.linalg.solve(M, g)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                R2 = _exp_so3(step[:3]) @ R
                t2 = t + step[3:]
                r2 = self.residual(R2, t2)
                c2 = float(r2 @ r2) if np.isfinite(r2).all() else np.inf
                if c2 < cost:
                    R, t, r, improved = R2, t2, r2, True
                    lam = max(lam / 10.0, LM_MIN_DAMPING)
                    small = np.abs(step).max() < LM_MIN_STEP or cost - c2 < LM_MIN_DECREASE * max(cost, 1e-30)
                    cost = c2
                    break
                lam *= 10.0
            if not improved or small:
                break
        return R, t, r


def _covariance(problem, R, t, sigma):
    J = problem.jacobian(R, t)
    info = J.T @ J
    try:
        return sigma ** 2 * np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return UNDETERMINED_COVARIANCE.copy()


def estimate_marker_pose(corners, size, camera, corner_sigma_px=0.3, previous=None,
                         ambiguity_weight=AMBIGUITY_WEIGHT, temporal_prior=TEMPORAL_PRIOR, start=None):
    """
    Pose of a square marker of side ``size`` from its image corners.

    Parameters
    ----------
    corners : array_like, shape (4, 2)
        Corner pixels in OpenCV order (as ``fiducial_detection.Detection.corners``), distorted image.
    size : float
        Side of the black square, m (> 0).
    camera : CameraModel or tuple
        The camera, or ``(K (3,3), D (n,), distortion_model)``.
    corner_sigma_px : float
        Standard deviation of each corner coordinate, px (> 0); the covariance uses the larger
        of this and the residual-based estimate when the residuals are grossly larger.
    previous : MarkerPose, Transform or ndarray (3, 3), optional
        Previous pose (or rotation) of the same marker; used to pick between ambiguous solutions.
    ambiguity_weight : float
        Likelihood weight of the worse-fitting solution above which the data alone do not resolve the
        ambiguity (then ``previous``, if given, decides).
    temporal_prior : float
        Prior probability (0.5..1) that the marker did not flip since ``previous``; combined with the
        likelihoods into ``alternative_weight``.
    start : MarkerPose, optional
        A pose of the same marker from corners within a fraction of a pixel of these (a static marker in
        the previous image): its two solutions start the refinement instead of IPPE_SQUARE, which then
        converges in one or two steps onto the same minima.

    Returns
    -------
    MarkerPose

    Raises
    ------
    ValueError
        For malformed corners, a non-positive size or sigma, or corners that cannot be undistorted.

    """
    uv = np.asarray(corners, dtype=np.float64)
    if uv.shape != (4, 2) or not np.all(np.isfinite(uv)):
        raise ValueError('corners must be a finite (4, 2) array of pixels, got shape %s' % (uv.shape,))
    size = float(size)
    if not np.isfinite(size) or size <= 0:
        raise ValueError('marker size must be a positive number of metres, got %r' % size)
    sigma = float(corner_sigma_px)
    if not np.isfinite(sigma) or sigma <= 0:
        raise ValueError('corner_sigma_px must be > 0, got %r' % corner_sigma_px)
    cam = _as_camera(camera)
    problem = _Problem(cam, marker_object_points(size), uv)
    sols = _refined_solutions(problem, cam, uv) if start is None else _restarted_solutions(problem, start)
    errs = [float(np.sqrt(float(r @ r) / 4.0)) for _, _, r in sols]  # RMS corner distance, px
    ssr = [float(r @ r) for _, _, r in sols]
    best = int(np.argmin(ssr))
    # corner noise: the assumed one, or what the residuals demand when grossly larger (2 dof: chi2 test)
    s2 = ssr[best] / max(8 - 6, 1)
    sigma_eff = sigma if s2 <= (RESIDUAL_SIGMA_FACTOR * sigma) ** 2 else float(np.sqrt(s2))
    chosen, w_alt, ratio = best, 0.0, 0.0
    if len(sols) == 2:
        ratio = min(errs) / max(max(errs), 1e-12)
        chosen, w_alt = _choose_solution(sols, ssr, best, sigma_eff, _previous_rotation(previous),
                                         ambiguity_weight, temporal_prior)
    R, t, r = sols[chosen]
    cov = _covariance(problem, R, t, sigma_eff)
    alternative = None
    total = cov
    if len(sols) == 2:
        Ra, ta, _ = sols[1 - chosen]
        cov_a = _covariance(problem, Ra, ta, sigma_eff)
        alternative = PoseSolution(Ra, ta, errs[1 - chosen], cov_a)
        # second moment about the chosen pose of the two-solution mixture
        delta = np.concatenate([_log_so3(Ra @ R.T), ta - t])
        total = (1.0 - w_alt) * cov + w_alt * (cov_a + np.outer(delta, delta))
    return MarkerPose(rotation=R, translation=t, covariance=0.5 * (total + total.T),
                      reprojection_error=errs[chosen], ambiguity_ratio=float(ratio), alternative=alternative,
                      alternative_weight=w_alt, size=size, sigma_px=sigma_eff, chosen_covariance=cov)


def _refined_solutions(problem, cam, uv):
    """
    Both IPPE_SQUARE solutions, refined on the pixel error: list of (R (3, 3), t (3,), residual (8,)).

    Solutions behind the camera are dropped, and a second one that converged onto the first.
    """
    xy = np.asarray(cam.undistort_points(uv), dtype=np.float64).reshape(4, 2)
    if not np.all(np.isfinite(xy)):
        raise ValueError('marker corners %s cannot be undistorted with this camera model' % uv.tolist())
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(problem.X, xy.reshape(4, 1, 2), np.eye(3), None,
                                             flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if n < 1:
        raise ValueError('IPPE_SQUARE found no pose for corners %s' % uv.tolist())
    sols = []
    for rv, tv in zip(rvecs[:n], tvecs[:n]):
        R0 = _exp_so3(rv)
        t0 = np.asarray(tv, dtype=np.float64).ravel()
        R, t, r = problem.refine(R0, t0)
        if not np.all(np.isfinite(r)) or t[2] <= 0:
            continue
        sols.append((R, t, r))
    if not sols:
        raise ValueError('no valid marker pose in front of the camera for corners %s' % uv.tolist())
    if len(sols) == 2 and np.linalg.norm(_log_so3(sols[0][0] @ sols[1][0].T)) < SAME_SOLUTION_RAD:
        sols = sols[:1]
    return sols


def _restarted_solutions(problem, start):
    """Refine the solutions of pose ``start`` (MarkerPose) on the corners of ``problem``: as above."""
    starts = [(start.rotation, start.translation)]
    if start.alternative is not None:
        starts.append((start.alternative.rotation, start.alternative.translation))
    sols = []
    for R0, t0 in starts:
        R, t, r = problem.refine(np.asarray(R0, dtype=np.float64), np.asarray(t0, dtype=np.float64),
                                 iterations=RESTART_ITERATIONS)
        if np.all(np.isfinite(r)) and t[2] > 0:
            sols.append((R, t, r))
    if not sols:
        raise ValueError('no valid marker pose in front of the camera for corners %s' % problem.uv.tolist())
    return sols


def _choose_solution(sols, ssr, best, sigma_eff, prev_R, ambiguity_weight, temporal_prior):
    """
    Index of the solution to keep and the probability of the other one, of two solutions.

    ``ssr`` are their squared residual sums, px^2, ``best`` the index of the smaller; when the data leave
    the ambiguity open (the worse one keeps more than ``ambiguity_weight``), the one nearer the previous
    rotation ``prev_R`` (3, 3) is kept, with the temporal prior in the weight.
    """
    other = 1 - best
    # likelihood weight of the worse-fitting solution under Gaussian corner noise
    chi = (ssr[other] - ssr[best]) / (2.0 * sigma_eff ** 2)
    w_other = float(1.0 / (1.0 + np.exp(np.clip(chi, -50.0, 50.0))))
    if prev_R is None or w_other <= ambiguity_weight:
        return best, w_other
    angles = [np.linalg.norm(_log_so3(R @ prev_R.T)) for R, _, _ in sols]
    chosen = int(np.argmin(angles))
    lik = {best: 1.0 - w_other, other: w_other}
    a_ = lik[1 - chosen] * (1.0 - temporal_prior)
    return chosen, float(a_ / (a_ + lik[chosen] * temporal_prior))


def _previous_rotation(previous):
    if previous is None:
        return None
    if isinstance(previous, (MarkerPose, Transform, PoseSolution)):
        return np.asarray(previous.rotation, dtype=float)
    R = np.asarray(previous, dtype=float)
    if R.shape != (3, 3):
        raise ValueError('previous must be a MarkerPose, Transform or (3, 3) rotation, got shape %s'
                         % (R.shape,))
    return R


def _point_jacobian(R, point):
    # p_cam = expm(skew(delta)) R p + t  ->  d/d delta = -skew(R p), d/dt = I
    return np.hstack([-_skew(R @ point), np.eye(3)])


def point_covariance(pose, point_marker):
    """
    Covariance (3, 3), m^2, of a marker-frame point (e.g. the microphone) in the camera frame.

    Parameters
    ----------
    pose : MarkerPose
        Result of :func:`estimate_marker_pose`.
    point_marker : array_like, shape (3,)
        The point in the marker frame, m.

    Returns
    -------
    ndarray, shape (3, 3)
        Second moment about ``pose.rotation @ point + pose.translation``, including the unresolved
        alternative solution with its weight (the point may jump a lot between the two solutions when it
        is far from the marker centre).

    """
    p = np.asarray(point_marker, dtype=float).reshape(3)
    cov_c = pose.chosen_covariance if pose.chosen_covariance is not None else pose.covariance
    J = _point_jacobian(pose.rotation, p)
    out = J @ cov_c @ J.T
    alt = pose.alternative
    if alt is not None and pose.alternative_weight > 0.0:
        Ja = _point_jacobian(alt.rotation, p)
        d = (alt.rotation @ p + alt.translation) - (pose.rotation @ p + pose.translation)
        w = pose.alternative_weight
        out = (1.0 - w) * out + w * (Ja @ alt.covariance @ Ja.T + np.outer(d, d))
    return 0.5 * (out + out.T)


def point_in_camera(pose, point_marker):
    """Marker-frame point (3,) in the camera frame, m, shape (3,)."""
    return pose.rotation @ np.asarray(point_marker, dtype=float).reshape(3) + pose.translation
