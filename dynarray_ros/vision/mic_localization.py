# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Wireless microphones located in one camera image: detection -> marker pose -> offset -> world -> track.

This is the per-image pipeline of the ``mic_localizer`` node, free of ROS:

1. ``FiducialDetector`` finds the markers of the array file's dictionary (the images are a sequence: see
   "What runs on which image" below);
2. ids not in the array file are ignored and counted; an id seen twice in one image is ambiguous (which one
   is the microphone?) and neither is used;
3. ``estimate_marker_pose`` gives camera <- marker with a 6x6 covariance; the microphone offset (marker
   frame) is mapped into the camera frame with its 3x3 covariance;
4. the uncertainty of the intrinsics (focal length, principal point) is added to the camera-frame
   covariance (``uncertainty.intrinsics_point_covariance``): without it the predicted 3-sigma covered
   44 % of the errors of a calibrated camera, with it 99 % (docs/vision_accuracy.md);
5. camera -> base (array file camera mount) -> world (odometry at the image stamp) rotates the position and
   the covariance (odometry uncertainty is not modelled);
6. ``MicrophoneTracker`` rejects jumps, accepts confirmed moves, fuses repeated sightings, times out.

What runs on which image: every image gets OpenCV's segmentation and decoding of the whole frame (a new
marker is found in the first image it is in), the edge fit of every marker, the marker pose and the
tracker.  The expensive part, the pattern fit of a marker's corners, runs when the marker's microphones
have no track yet, when a track has pending out-of-gate sightings (it may have moved), when the marker's
edge-fit corners moved more than ``DetectorSettings.static_shift_px`` (0.15 px) since its last pattern fit,
and at least every ``static_max_frames`` (30) images.  Otherwise (a static, certain track) the corners are
this image's edge fit plus the last pattern fit's correction, and the pose refinement starts from the
marker's pose in the image before (two steps instead of IPPE and up to 15 per solution).  A tracked
marker that moved gets the full fit started from its correction and blur in the image before.  Each such
sighting is a new measurement (new pixels, the same corner noise), fused as any other.  The second pass's
rejected candidates that failed are tried again at the same place only every ``rescue_retry_frames``
images.

The tunables of the three stages are ``DetectorSettings``, ``MarkerPoseSettings`` and ``TrackerSettings``
(array-file sections ``tuning.detector``, ``tuning.marker_pose``, ``tuning.tracker``).
"""

from dataclasses import dataclass, field, replace
from typing import Dict, List

import numpy as np

from dynarray_ros.core.geometry import Transform
from dynarray_ros.core.microphone import isotropic_sigma
from dynarray_ros.vision.fiducial_detection import DetectorSettings, FiducialDetector
from dynarray_ros.vision.marker_pose import (AMBIGUITY_WEIGHT, estimate_marker_pose, MarkerPoseSettings,
                                             point_covariance, point_in_camera)
from dynarray_ros.vision.mic_tracking import MicrophoneTracker, TrackerSettings
from dynarray_ros.vision.uncertainty import intrinsics_point_covariance


@dataclass
class LocatedMicrophone:
    """
    One microphone sighting in one image.

    Attributes
    ----------
    name : str
    channel : int
    marker_id : int
    stamp : float
        Image stamp, s.
    position : ndarray, shape (3,)
        World position of the microphone from this image alone, m.
    covariance : ndarray, shape (3, 3)
        Its world covariance, m^2.
    position_camera : ndarray, shape (3,)
        The same point in the camera optical frame, m.
    covariance_camera : ndarray, shape (3, 3)
        Camera-frame covariance, m^2.
    pose : MarkerPose
        The marker pose (camera <- marker).
    status : str
        Tracker outcome: 'new', 'fused', 'outlier' or 'moved'.

    """

    name: str
    channel: int
    marker_id: int
    stamp: float
    position: np.ndarray
    covariance: np.ndarray
    position_camera: np.ndarray
    covariance_camera: np.ndarray
    pose: object
    status: str = ''

    @property
    def sigma(self):
        """Largest 1-sigma world position uncertainty, m."""
        return isotropic_sigma(self.covariance)


@dataclass
class ImageResult:
    """
    Everything one image produced.

    Attributes
    ----------
    stamp : float
        Image stamp, s.
    located : list of LocatedMicrophone
        Every microphone sighting (including ones the tracker rejected, see ``status``).
    tracks : dict[str, MicrophoneTrack]
        Tracks updated by this image (status 'new', 'fused' or 'moved'): what a node publishes.
    detections : list of Detection
        Every decoded marker.
    unknown_ids : list of int
        Decoded ids not in the array file (ignored).
    duplicate_ids : list of int
        Array ids decoded more than once (not used).
    events : list of TrackEvent
        Track events ('new', 'moved', 'lost') since the previous image.
    warnings : list of str
        Human-readable problems with this image (the node logs them, throttled).

    """

    stamp: float
    located: List[LocatedMicrophone] = field(default_factory=list)
    tracks: Dict[str, object] = field(default_factory=dict)
    detections: list = field(default_factory=list)
    unknown_ids: List[int] = field(default_factory=list)
    duplicate_ids: List[int] = field(default_factory=list)
    events: list = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)


def _camera_mount_transform(config):
    cam = config.camera
    if hasattr(cam, 'transform'):
        T = cam.transform
        return T() if callable(T) else T
    return Transform.from_pose(np.asarray(cam.position, dtype=float),
                               np.asarray(cam.orientation, dtype=float))


def _settings(given, cls, config):
    """``given``, else the array file's ``tuning`` section for ``cls`` (defaults without one)."""
    if given is not None:
        if not isinstance(given, cls):
            raise TypeError('expected %s, got %s' % (cls.__name__, type(given).__name__))
        return given
    return config.settings(cls) if hasattr(config, 'settings') else cls()


class MicLocalizer:
    """
    Locate the array file's fiducial microphones in camera images.

    Parameters
    ----------
    config : ArrayConfig (or an object with ``fiducials.dictionary``, ``fiducials.size``, ``camera``
        (``position`` (3,), ``orientation`` (4,) x, y, z, w, optical -> base) and ``microphones``
        with ``name``, ``channel``, ``mount``, ``fiducial_id``, ``offset`` (3,) m, ``size`` m or None)
    camera : CameraModel, optional
        Intrinsics; can be set later with :meth:`set_camera` (images before that are refused).
    detector : DetectorSettings, optional
        Detector settings, including the camera's encoding gamma (``camera_gamma``, 2.2 for sRGB-like
        output) and the fitted side correction (``edge_offset_px``, as ``calibrate_camera refine-focal
        --fit-edge-offset`` printed it for the same gamma).
    pose : MarkerPoseSettings, optional
        Corner noise of the pose covariance and the calibration uncertainty added to every position
        (``focal_rel_std`` adds the depth uncertainty ``z focal_rel_std``; 0 treats a value as exact).
    tracker : TrackerSettings, optional
        Settings of the track keeper.

    Settings not given come from the array file's ``tuning`` section (``config.settings``), else the
    defaults.

    """

    def __init__(self, config, camera=None, detector=None, pose=None, tracker=None):
        self.config = config
        self.detector = FiducialDetector(config.fiducials.dictionary,
                                         _settings(detector, DetectorSettings, config))
        self.pose_settings = _settings(pose, MarkerPoseSettings, config)
        self.base_from_camera = _camera_mount_transform(config)
        self.mics_by_id = {}
        for m in config.microphones:
            if getattr(m, 'mount', None) != 'fiducial' or m.fiducial_id is None:
                continue
            self.mics_by_id.setdefault(int(m.fiducial_id), []).append(m)
        channels = {m.name: int(m.channel) for ms in self.mics_by_id.values() for m in ms}
        self.tracker = MicrophoneTracker(_settings(tracker, TrackerSettings, config), channels=channels)
        self.camera = camera
        self._previous_world_rotation = {}
        self._last_pose = {}  # marker id -> (its MarkerPose, the image count when it was estimated)
        self.counters = {'images': 0, 'detections': 0, 'unknown_ids': 0, 'duplicate_ids': 0,
                         'pose_failures': 0, 'sightings': 0, 'ambiguous_poses': 0, 'no_camera': 0}

    def set_camera(self, camera):
        """Use these intrinsics (a CameraModel) from now on."""
        self.camera = camera

    def set_intrinsics_uncertainty(self, focal_rel_std, principal_point_std_px):
        """
        Set the calibration uncertainty added to every position covariance.

        Parameters
        ----------
        focal_rel_std : float
            One-sigma relative focal-length uncertainty (dimensionless, >= 0).
        principal_point_std_px : float or (float, float)
            One-sigma principal-point uncertainty of cx (and cy), px, >= 0.

        """
        self.pose_settings = replace(self.pose_settings, focal_rel_std=focal_rel_std,
                                     principal_point_std_px=principal_point_std_px)

    def marker_size(self, mic):
        """Marker side of a microphone, m."""
        if hasattr(self.config, 'marker_size'):
            return float(self.config.marker_size(mic))
        return float(mic.size if getattr(mic, 'size', None) is not None else self.config.fiducials.size)

    def process_image(self, gray, stamp, world_from_base, mosaic=None, bayer_pattern=None):
        """
        Detect, locate and track the microphones in one image.

        Parameters
        ----------
        gray : ndarray, shape (h, w) uint8 (or (h, w, 3) BGR uint8, converted)
            The image, distorted as it came from the camera.
        stamp : float
            Image stamp, s.
        world_from_base : Transform
            Robot pose (world <- base) at the image stamp, from odometry.
        mosaic : ndarray, shape (h, w) uint8, optional
            The raw Bayer samples of a ``bayer_*8`` image (``DecodedImage.mosaic``): the corners are then
            refined on the raw samples in linear light (``FiducialDetector.detect``).
        bayer_pattern : str, optional
            Its pattern (``DecodedImage.bayer_pattern``); required with ``mosaic``.

        Returns
        -------
        ImageResult

        Raises
        ------
        ValueError
            If no camera model was set or the image does not match it (callers count and keep going).

        """
        if self.camera is None:
            self.counters['no_camera'] += 1
            raise ValueError('no camera model yet: cannot locate markers without camera_info')
        img = np.asarray(gray)
        if img.ndim == 3 and img.shape[2] in (3, 4):
            import cv2
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        if img.ndim != 2 or img.dtype != np.uint8:
            raise ValueError('image must be uint8 (h, w) grey or (h, w, 3) BGR, got %s %s'
                             % (img.dtype, img.shape))
        if (img.shape[1], img.shape[0]) != (self.camera.width, self.camera.height):
            raise ValueError('image is %dx%d but camera_info says %dx%d'
                             % (img.shape[1], img.shape[0], self.camera.width, self.camera.height))
        stamp = float(stamp)
        self.counters['images'] += 1
        world_from_camera = world_from_base.compose(self.base_from_camera)
        Rwc = world_from_camera.rotation
        result = ImageResult(stamp=stamp)
        tracked = self._static_ids()
        if mosaic is not None:
            dets = self.detector.detect(img, mosaic, bayer_pattern, tracked_ids=tracked)
        else:
            dets = self.detector.detect(img, tracked_ids=tracked)
        result.detections = dets
        self.counters['detections'] += len(dets)
        by_id = {}
        for d in dets:
            by_id.setdefault(d.id, []).append(d)
        for mid, group in sorted(by_id.items()):
            if mid not in self.mics_by_id:
                result.unknown_ids.append(mid)
                self.counters['unknown_ids'] += len(group)
                continue
            if len(group) > 1:
                result.duplicate_ids.append(mid)
                self.counters['duplicate_ids'] += 1
                result.warnings.append('marker id %d seen %d times in one image: ambiguous, not used'
                                       % (mid, len(group)))
                continue
            det = group[0]
            for mic in self.mics_by_id[mid]:
                self._locate(result, det, mic, world_from_camera, Rwc, stamp)
        result.events = self.tracker.pop_events()
        self.tracker.expire(stamp)
        result.events += self.tracker.pop_events()
        return result

    def _static_ids(self):
        """Marker ids whose every microphone has a track and no pending out-of-gate sightings."""
        return {mid for mid, mics in self.mics_by_id.items()
                if all(self.tracker.track(m.name) is not None and not self.tracker.track(m.name).pending
                       for m in mics)}

    def _locate(self, result, det, mic, world_from_camera, Rwc, stamp):
        size = self.marker_size(mic)
        settings = self.pose_settings
        prev = self._previous_world_rotation.get(det.id)
        prev_cam = None if prev is None else Rwc.T @ prev
        # a static marker's pose of the image before starts the refinement (same minima, fewer steps)
        last = self._last_pose.get(det.id)
        start = last[0] if det.static and last is not None and last[1] == self.counters['images'] - 1 \
            and last[0].size == size else None
        try:
            pose = estimate_marker_pose(det.corners, size, self.camera, settings.corner_sigma_px,
                                        previous=prev_cam, start=start)
        except ValueError as exc:
            self.counters['pose_failures'] += 1
            result.warnings.append('marker id %d: no pose (%s)' % (det.id, exc))
            return
        if pose.alternative_weight > AMBIGUITY_WEIGHT:  # counted as an ambiguous pose
            self.counters['ambiguous_poses'] += 1
        offset = np.zeros(3) if getattr(mic, 'offset', None) is None else np.asarray(mic.offset, dtype=float)
        p_cam = point_in_camera(pose, offset)
        C_cam = point_covariance(pose, offset)
        if settings.focal_rel_std > 0 or any(settings.principal_point_std_px):
            C_cam = C_cam + intrinsics_point_covariance(p_cam, self.camera, settings.focal_rel_std,
                                                        *settings.principal_point_std_px)
        p_world = world_from_camera.apply(p_cam)
        C_world = Rwc @ C_cam @ Rwc.T
        C_world = 0.5 * (C_world + C_world.T)
        self._previous_world_rotation[det.id] = Rwc @ pose.rotation
        self._last_pose[det.id] = (pose, self.counters['images'])
        status = self.tracker.observe(mic.name, stamp, p_world, C_world, channel=int(mic.channel))
        self.counters['sightings'] += 1
        loc = LocatedMicrophone(name=mic.name, channel=int(mic.channel), marker_id=int(det.id), stamp=stamp,
                                position=p_world, covariance=C_world, position_camera=p_cam,
                                covariance_camera=C_cam, pose=pose, status=status)
        result.located.append(loc)
        if status != 'outlier':
            result.tracks[mic.name] = self.tracker.track(mic.name)

    def known(self, stamp):
        """Tracked microphones known at ``stamp`` (s): dict[name -> KnownMicrophone]."""
        return self.tracker.known(stamp)

    def diagnostics(self) -> Dict[str, int]:
        """Counters of the localizer, detector and tracker, for a diagnostics message."""
        out = dict(self.counters)
        out['second_pass_detections'] = self.detector.n_upscaled + self.detector.n_model_decoded
        out['model_decoded_detections'] = self.detector.n_model_decoded
        out['static_detections'] = self.detector.n_static
        out['second_pass_skipped_candidates'] = self.detector.n_rescue_skipped
        for k, v in self.tracker.counters.items():
            out['track_' + k] = v
        return out
