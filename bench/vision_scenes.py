# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Shared scenes of the vision accuracy studies (bench/figure2.py, bench/pose_accuracy.py and their tests).

The camera is a 640x480, 60 degree horizontal field-of-view camera with mild barrel distortion; the images
come from ``dynarray_ros.simulation.camera_renderer`` with realistic defaults (mild defocus, Bayer mosaic and
edge-aware demosaic, shot and read noise, gamma, a lighting gradient with vignetting, a cluttered
backdrop).  The calibration pipeline is the one a user runs: board images -> ``calibrate_intrinsics``;
fiducial images at known separations -> ``refine_focal_length``; then measurement with the refined camera.

Calibration boards (chessboard, ChArUco) are rendered by the same ray-traced renderer: the board print is
handed to it as a square grid of printed cells (see :func:`render_board`).
"""

from contextlib import contextmanager
from dataclasses import dataclass, replace
import math
import time

import cv2
import numpy as np

from dynarray_ros.calibration.board import BoardSpec, detect_board
from dynarray_ros.calibration.focal_refinement import FiducialPairView, refine_focal_length
from dynarray_ros.calibration.intrinsics import calibrate_intrinsics
from dynarray_ros.simulation import camera_renderer
from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene, RenderOptions
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.fiducial_detection import DetectorSettings, FiducialDetector
from dynarray_ros.vision.uncertainty import intrinsics_point_covariance

DICTIONARY = 'DICT_4X4_50'
MARKER_SIZE = 0.12  # m, as in config/array.yaml
TRUE_D = (-0.08, 0.03, 0.0, 0.0, 0.0)  # plumb_bob k1 k2 p1 p2 k3 of the simulated lens
# the board used for intrinsics: 8x8 squares of 35 mm (7x7 inner corners), printed on a plate
BOARD = BoardSpec('chessboard', 8, 8, 0.035)
CHARUCO = BoardSpec('charuco', 8, 8, 0.035, marker_size=0.035 * 6 / 8, dictionary='DICT_4X4_50')


def true_camera():
    """Return the simulated camera: 640x480, 60 deg HFOV (fx = fy = 554.26 px), mild barrel distortion."""
    return CameraModel.from_fov(640, 480, 60.0, D=TRUE_D, distortion_model='plumb_bob',
                                frame_id='camera_optical')


def realistic_options(rng, **overrides):
    """
    Return render options of a real indoor camera: blur, Bayer + demosaic, noise, light, clutter.

    A new lighting direction, strength, exposure and backdrop are drawn from ``rng`` (numpy Generator).
    """
    opts = RenderOptions(
        samples_per_pixel=16, quiet_zone=1.0, mount_margin=0.02,
        background='clutter', background_seed=int(rng.integers(0, 1 << 30)), n_clutter_shapes=60,
        exposure=float(rng.uniform(0.85, 1.1)), light_gradient=float(rng.uniform(0.2, 0.6)),
        light_angle_deg=float(rng.uniform(0.0, 360.0)), vignetting=0.2,
        defocus_sigma_px=float(rng.uniform(0.5, 0.8)),
        bayer_pattern='rggb', demosaic_method='edge_aware',
        full_well_electrons=8000.0, read_noise=0.004, gamma=2.2)
    return replace(opts, **overrides)


def facing_pose(position, tilt_deg=(0.0, 0.0), roll_deg=0.0):
    """
    Return a marker pose (4, 4) facing the camera at ``position`` (3,) m, tilted and rolled.

    Tilts rotate the marker about its own x and y axes (degrees); 0 faces the camera's z axis.
    """
    R0 = np.diag([1.0, -1.0, -1.0])  # marker z toward the camera, marker y up in the image
    ax, ay = (math.radians(a) for a in tilt_deg)
    Rx = cv2.Rodrigues(np.array([ax, 0.0, 0.0]))[0]
    Ry = cv2.Rodrigues(np.array([0.0, ay, 0.0]))[0]
    Rz = cv2.Rodrigues(np.array([0.0, 0.0, math.radians(roll_deg)]))[0]
    T = np.eye(4)
    T[:3, :3] = R0 @ Rx @ Ry @ Rz
    T[:3, 3] = position
    return T


# ------------------------------------------------------------------------------------ calibration boards

def board_cells(board):
    """
    Return the print of a square board as ``(cells, cells)`` bool (True = white), row 0 at the top.

    Chessboard: one cell per square, the top-left square black.  ChArUco: OpenCV's own board image at
    ``(marker bits + 4)`` cells per square, so the markers sit on whole cells.
    """
    if board.columns != board.rows:
        raise ValueError('the renderer prints square patterns only; use a board with columns == rows')
    n = board.columns
    if board.kind == 'chessboard':
        r, c = np.mgrid[0:n, 0:n]
        return (r + c) % 2 == 1
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
    k = dictionary.markerSize + 4
    if abs(board.marker_size / board.square_size - (k - 2) / k) > 1e-9:
        raise ValueError(f'render a ChArUco board with marker_size = {(k - 2) / k} square_size')
    img = board.charuco_board().generateImage((n * k, n * k), marginSize=0, borderBits=1)
    return img > 127


@contextmanager
def _printed(name, cells):
    """Let the renderer print ``cells`` for the pseudo-dictionary ``name`` (prints are cell grids)."""
    original = camera_renderer.marker_cells
    cells = np.asarray(cells, dtype=bool)

    def lookup(dictionary_name, marker_id):
        if dictionary_name == name:
            return cells
        return original(dictionary_name, marker_id)

    camera_renderer.marker_cells = lookup
    try:
        yield
    finally:
        camera_renderer.marker_cells = original


def render_board(camera, board, T_cam_board_centre, options, rng):
    """Render a board whose centre is at ``T_cam_board_centre`` (4, 4); returns the RenderResult."""
    cells = board_cells(board)
    side = board.columns * board.square_size
    n_cells = cells.shape[0]
    # a white margin of one square around the pattern, as on a printed target
    opts = replace(options, quiet_zone=float(n_cells / board.columns), mount_margin=0.0)
    with _printed('__board__', cells):
        return render_scene(camera, [MarkerPlacement(0, T_cam_board_centre, side)], '__board__', opts, rng)


def board_views(camera, board, n_views, rng, options_fn=realistic_options, samples_per_pixel=16):
    """
    Render and detect ``n_views`` board views spread over the image, 0.45-0.9 m, tilted up to 40 deg.

    Returns
    -------
    detections : list of BoardDetection
    n_rendered : int

    """
    dets = []
    for i in range(n_views):
        u = rng.uniform(0.25, 0.75) * camera.width
        v = rng.uniform(0.25, 0.75) * camera.height
        z = rng.uniform(0.45, 0.9)
        ray = camera.undistort_points(np.array([[u, v]]))[0]
        pos = np.array([ray[0] * z, ray[1] * z, z])
        T = facing_pose(pos, tilt_deg=rng.uniform(-40, 40, 2), roll_deg=rng.uniform(-20, 20))
        opts = replace(options_fn(rng), samples_per_pixel=samples_per_pixel)
        res = render_board(camera, board, T, opts, rng)
        det = detect_board(res.gray, board, f'board_{i:02d}')
        if det is not None:
            dets.append(det)
    return dets, n_views


# ----------------------------------------------------------------------------------- fiducial scenes

@dataclass
class FiducialScene:
    """Markers at known poses: ``poses`` dict id -> (4, 4) camera <- marker, ``size`` m."""

    poses: dict
    size: float = MARKER_SIZE

    def placements(self):
        """Return the renderer's marker list."""
        return [MarkerPlacement(i, T, self.size) for i, T in self.poses.items()]

    def centre(self, mid):
        """Return the true centre of marker ``mid``, (3,) m, camera frame."""
        return self.poses[mid][:3, 3].copy()

    def distance(self, a, b):
        """Return the true centre distance of markers a and b, m."""
        return float(np.linalg.norm(self.centre(a) - self.centre(b)))


# The camera publishes its raw mosaic (bayer_rggb8) and the detector refines corners on the raw samples,
# as mic_localizer does; False: the detector sees only the camera's demosaiced grey image.
USE_MOSAIC = True


def detect_frames(scene, camera_true, detector, n_frames, rng, options_fn=realistic_options,
                  return_true=False, use_mosaic=None):
    """
    Render ``n_frames`` frames of a still scene (same light and backdrop, new noise) and detect.

    ``use_mosaic`` (default :data:`USE_MOSAIC`) hands the detector the raw Bayer mosaic too.

    Returns
    -------
    list of dict[int, ndarray (4, 2)]
        Detected corners per frame (first detection of each id); with ``return_true`` also the true
        corners per frame.

    """
    opts = options_fn(rng)
    frames, truths = [], []
    for _ in range(n_frames):
        res = render_scene(camera_true, scene.placements(), DICTIONARY, opts, rng)
        found = {}
        mosaic = USE_MOSAIC if use_mosaic is None else use_mosaic
        dets = (detector.detect(res.gray, res.bayer, opts.bayer_pattern) if mosaic and res.bayer is not None
                else detector.detect(res.gray))
        for d in dets:
            if d.id in scene.poses and d.id not in found:
                found[d.id] = d.corners
        frames.append(found)
        truths.append(res.true_corners)
    return (frames, truths) if return_true else frames


def prints_overlap(positions, marker_size, mount_margin=0.02, margin=0.02):
    """
    Whether any two marker prints at ``positions`` (n, 3) m overlap in the image (bounding circles).

    A print is the tag, its one-cell quiet zone (4x4 tags: ``marker_size / 6``) and the mount plate; its
    circle has radius ``(half-diagonal + margin) / z`` in normalized image coordinates.
    """
    p = np.asarray(positions, dtype=float)
    half = marker_size / 2.0 + marker_size / 6.0 + mount_margin
    r = (math.sqrt(2.0) * half + margin) / p[:, 2]
    uv = p[:, :2] / p[:, 2:3]
    for i in range(len(p)):
        for j in range(i + 1, len(p)):
            if np.linalg.norm(uv[i] - uv[j]) < r[i] + r[j]:
                return True
    return False


def refinement_scenes(rng, n_scenes=8, marker_size=MARKER_SIZE, max_draws=200):
    """
    Scenes for the focal refinement: four markers spread in depth (1-3.5 m) or sideways (1.2-2.5 m).

    Layouts whose prints would overlap in the image are drawn again (a user lays the tags out so that
    none hides part of another's quiet zone or mount; a hidden quiet zone biases the far tag's corners
    and, through the refinement, the focal length).
    """
    scenes = []
    for k in range(n_scenes):
        for _ in range(max_draws):
            if k % 2 == 0:  # a row receding from the camera
                zs = np.sort(rng.uniform(1.0, 3.5, 4))
                xs = np.array([-0.35, -0.12, 0.12, 0.35])[rng.permutation(4)] * (1.0 + 0.3 * rng.random())
                ys = rng.uniform(-0.15, 0.15, 4)
            else:  # a row across the view
                z0 = rng.uniform(1.2, 2.5)
                half = 0.75 * z0 * math.tan(math.radians(27.0))
                xs = np.linspace(-half, half, 4) + rng.uniform(-0.03, 0.03, 4)
                zs = z0 + rng.uniform(-0.05, 0.05, 4)
                ys = rng.uniform(-0.2, 0.2, 4)
            if not prints_overlap(np.stack([xs, ys, zs], axis=1), marker_size):
                break
        else:
            raise RuntimeError(f'no refinement layout without overlapping prints in {max_draws} draws')
        poses = {}
        for j, mid in enumerate((10, 11, 12, 13)):
            poses[mid] = facing_pose(np.array([xs[j], ys[j], zs[j]]), tilt_deg=rng.uniform(-15, 15, 2),
                                     roll_deg=rng.uniform(-10, 10))
        scenes.append(FiducialScene(poses, marker_size))
    return scenes


def pair_views(scenes, frames_per_scene):
    """Build the pair views: every pair of every scene in every detected frame."""
    views = []
    for k, (scene, frames) in enumerate(zip(scenes, frames_per_scene)):
        ids = sorted(scene.poses)
        pairs = [(a, b, scene.distance(a, b)) for i, a in enumerate(ids) for b in ids[i + 1:]]
        for f, corners in enumerate(frames):
            views.append(FiducialPairView(corners, pairs, f'scene{k}/frame{f}'))
    return views


@dataclass
class CalibratedSystem:
    """What the calibration procedure produced, and how far it is from the truth."""

    camera: CameraModel
    marker_size: float
    edge_offset_px: float
    board_camera: CameraModel
    board_rms_px: float
    n_board_views: int
    refinement: object
    seconds: float
    intrinsic_std: dict = None

    def intrinsics_covariance(self, point_cam, inflation=1.0):
        """Covariance (3, 3) m^2 the calibration uncertainty adds at ``point_cam`` (see calibration)."""
        s = self.intrinsic_std or {}
        f_std = inflation * self.refinement.focal_scale_std
        return intrinsics_point_covariance(point_cam, self.camera, f_std, inflation * s.get('cx', 0.0),
                                           inflation * s.get('cy', 0.0))

    def report(self, camera_true):
        """Lines describing intrinsic errors before/after the refinement."""
        ft = camera_true.fx
        r = self.refinement
        return [f'board calibration: {self.n_board_views} views, RMS {self.board_rms_px:.3f} px, '
                f'fx {self.board_camera.fx:.2f} fy {self.board_camera.fy:.2f} px (true {ft:.2f}), '
                f'cx {self.board_camera.cx:.2f} cy {self.board_camera.cy:.2f} px',
                f'focal refinement: scale {self.refinement.focal_scale:.5f}, size scale '
                f'{self.refinement.size_scale:.5f}, edge offset {self.edge_offset_px:+.3f} px: '
                f'fx {self.camera.fx:.2f} px, marker {self.marker_size:.5f} m',
                f'refinement pairs: mean |e| {np.mean(np.abs(r.errors_before)) * 100:.3f} cm -> '
                f'{np.mean(np.abs(r.errors_after)) * 100:.3f} cm '
                f'({len(self.refinement.labels)} pairs, {self.seconds:.0f} s)']


def board_calibration(rng, n_board_views=15, board=BOARD, camera_true=None, samples_per_pixel=16, log=print):
    """Step 1 of the procedure: render board views and calibrate (IntrinsicCalibration)."""
    camera_true = camera_true or true_camera()
    dets, n = board_views(camera_true, board, n_board_views, rng, samples_per_pixel=samples_per_pixel)
    log(f'  {board.kind} found in {len(dets)}/{n} views')
    return calibrate_intrinsics(dets, (camera_true.width, camera_true.height), 'plumb_bob')


def calibrate_system(rng, detector, n_board_views=15, n_ref_scenes=8, ref_frames=3, board=BOARD,
                     fit_marker_size=False, fit_edge_offset=True, camera_true=None, calib=None,
                     marker_size=MARKER_SIZE, prior_inflation=2.0, log=print):
    """
    Run the user's calibration procedure on renders: board intrinsics, then fiducial refinement.

    ``calib`` reuses an earlier board calibration (it does not depend on the fiducial detector).  The
    board's focal-length standard deviation, times ``prior_inflation`` (None: no prior), is the prior of
    the refinement.
    """
    t0 = time.time()
    camera_true = camera_true or true_camera()
    if calib is None:
        calib = board_calibration(rng, n_board_views, board, camera_true, log)
    prior = None
    if prior_inflation is not None and 'fx' in calib.intrinsic_std:
        prior = prior_inflation * calib.intrinsic_std['fx'] / calib.camera.fx
    scenes = refinement_scenes(rng, n_ref_scenes, marker_size)
    frames = [detect_frames(s, camera_true, detector, ref_frames, rng) for s in scenes]
    ref = refine_focal_length(pair_views(scenes, frames), calib.camera, marker_size,
                              fit_marker_size=fit_marker_size, fit_edge_offset=fit_edge_offset,
                              focal_prior_std=prior)
    return CalibratedSystem(ref.camera, ref.marker_size, ref.edge_offset_px, calib.camera, calib.rms_px,
                            len(calib.labels), ref, time.time() - t0, dict(calib.intrinsic_std))


def make_detector(refinement=None, gamma=1.0, edge_offset_px=0.0, **params):
    """
    Make the fiducial detector the node runs: its defaults, or the given corner refinement.

    ``gamma`` is the camera's encoding gamma (``DetectorSettings.camera_gamma``, undone by the detector) and
    ``edge_offset_px`` the fitted side correction (``DetectorSettings.edge_offset_px``); further
    ``DetectorSettings`` fields as keywords.
    """
    if refinement is not None:
        params['corner_refinement'] = refinement
    return FiducialDetector(DICTIONARY, DetectorSettings(camera_gamma=float(gamma),
                                                         edge_offset_px=float(edge_offset_px), **params))
