# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The paper's section IV experiments, simulated end to end through the code the nodes run: the camera rig.

Experiment A (``hand_trials``: two wireless microphones moved by hand), experiment B
(``discovery_trials``: robot microphones plus discovered wireless microphones), their sound levels
(``sound_levels``) and statistics (``trial_statistics``) have their own modules; this one holds what they
share: the robot camera that renders the fiducials and the visual localizer that reads them.

The localizers of both take the array file's ``tuning`` (``localizer_settings``), as the node does.

Microphone positions come either from the camera (``variant='camera'``: images rendered by
``camera_renderer`` and processed by ``mic_localization.MicLocalizer``, the ``mic_localizer`` node's
core, with odometry-exact robot poses) or are known perfectly (``variant='known'``).

All positions are in the world frame (the room's floor centre at the origin, z up), m.
"""

from dataclasses import replace
import math
import time

import numpy as np

from dynarray_ros.acoustics.source_localization import ego_noise_of, SETTINGS_CLASSES
from dynarray_ros.core.geometry import Transform

#: where the wireless microphones' positions come from: the truth, or the camera
VARIANTS = ('known', 'camera')
# a marker nearer the camera than this (m, along the optical axis) is not counted as in view
_MIN_VIEW_DEPTH = 0.2
#: a marker's footprint is enlarged by this factor for the quiet zone around it
QUIET_ZONE_FACTOR = 1.5


def localizer_settings(config):
    """
    Return the ``SourceLocalizer`` settings a user's array file gives: keyword -> settings dataclass.

    Each section comes from the file's ``tuning`` (``config.settings``; the defaults without one), so a
    trial localizes as the node would with that file; extraction runs once, when a trial asks for the
    sources (``every_packet`` off), which does not change what ``sources()`` returns; ``ego_noise`` is the
    file's (``source_localization.ego_noise_of``), as the node's.
    """
    out = {name: config.settings(cls) for name, cls in SETTINGS_CLASSES.items()}
    out['extraction'] = replace(out['extraction'], every_packet=False)
    out['ego_noise'] = ego_noise_of(config)
    return out


class CameraRig:
    """
    The robot camera of the array file rendering fiducials, and the visual localizer reading them.

    Parameters
    ----------
    config : ArrayConfig
        Camera mount (base <- optical), fiducial dictionary and size, microphones.
    camera : CameraModel or None
        Intrinsics (default: the simulator's 640 x 480, fx = fy = 520 px pinhole).
    seed : int
        Seed of the image noise and the static clutter backdrop.
    pixel_noise : float
        Grey-level read noise (std, 0..255), as the simulator's default.
    mic_timeout_s : float
        Tracker timeout of the localizer, s.

    """

    def __init__(self, config, camera=None, seed=0, pixel_noise=2.0, mic_timeout_s=2.0):
        from dynarray_ros.simulation.camera_renderer import RenderOptions
        from dynarray_ros.vision.camera_model import CameraModel
        from dynarray_ros.vision.mic_localization import MicLocalizer
        from dynarray_ros.vision.mic_tracking import TrackerSettings

        self.config = config
        if camera is None:
            K = np.array([[520.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])
            camera = CameraModel(640, 480, K, np.zeros(5), 'plumb_bob', frame_id=config.camera.frame)
        self.camera = camera
        self.base_from_camera = config.camera.transform
        self.options = RenderOptions(samples_per_pixel=4, read_noise=pixel_noise / 255.0,
                                     background_seed=seed)
        self.rng = np.random.default_rng([seed, 0xCA3])
        self.localizer = MicLocalizer(config, camera=camera,
                                      tracker=TrackerSettings(mic_timeout_s=mic_timeout_s))
        self.fiducial_mics = {m.name: m for m in config.microphones if m.mount == 'fiducial'}
        self.n_images = 0
        self.seconds = 0.0

    def marker_pose_for(self, name, mic_position, face_towards, yaw_jitter=0.0):
        """
        Upright marker pose that puts microphone ``name`` at ``mic_position`` (3,) m, facing a point.

        Returns (rotation world <- marker (3, 3), marker centre (3,) m).
        """
        d = np.asarray(face_towards, float) - np.asarray(mic_position, float)
        yaw = math.atan2(d[1], d[0]) + yaw_jitter
        z = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        y = np.array([0.0, 0.0, 1.0])
        R = np.column_stack([np.cross(y, z), y, z])
        offset = np.asarray(self.fiducial_mics[name].offset if self.fiducial_mics[name].offset is not None
                            else np.zeros(3), float)
        return R, np.asarray(mic_position, float) - R @ offset

    def camera_position(self, world_from_base):
        """World position (3,) m of the camera centre."""
        return world_from_base.compose(self.base_from_camera).translation

    def in_view(self, world_from_base, markers, margin_px=8.0, max_incidence_deg=65.0):
        """
        Names of the microphones whose whole marker projects into the image, facing the camera.

        ``markers``: dict name -> (rotation (3, 3), centre (3,)).
        """
        from dynarray_ros.vision.marker_pose import marker_object_points
        T_cw = world_from_base.compose(self.base_from_camera).inverse()
        cam_pos = self.camera_position(world_from_base)
        out = []
        for name, (R, p) in markers.items():
            size = float(self.fiducial_mics[name].size or self.config.fiducials.size)
            corners = marker_object_points(size) @ R.T + p
            pc = T_cw.apply(corners)
            if np.any(pc[:, 2] < _MIN_VIEW_DEPTH):
                continue
            px = self.camera.project(pc)
            if (np.any(px < margin_px) or np.any(px[:, 0] > self.camera.width - margin_px)
                    or np.any(px[:, 1] > self.camera.height - margin_px)):
                continue
            to_cam = cam_pos - p
            cos_inc = float(R[:, 2] @ to_cam / np.linalg.norm(to_cam))
            if cos_inc < math.cos(math.radians(max_incidence_deg)):
                continue
            out.append(name)
        return out

    def observe(self, world_from_base, markers, stamp):
        """
        Render one image of ``markers`` (dict name -> (R, centre)) and run the localizer on it.

        Returns the ``mic_localization.ImageResult``.
        """
        from dynarray_ros.simulation.camera_renderer import MarkerPlacement, render_scene
        t0 = time.perf_counter()
        T_cw = world_from_base.compose(self.base_from_camera).inverse()
        placed = []
        for name, (R, p) in markers.items():
            m = self.fiducial_mics[name]
            size = float(m.size or self.config.fiducials.size)
            placed.append(MarkerPlacement(int(m.fiducial_id), T_cw.compose(Transform(R, p)), size))
        img = render_scene(self.camera, placed, self.config.fiducials.dictionary, self.options, self.rng)
        result = self.localizer.process_image(img.gray, stamp, world_from_base)
        self.n_images += 1
        self.seconds += time.perf_counter() - t0
        return result

    def known(self, stamp):
        """
        Wireless microphones the tracker knows at ``stamp`` (s): dict name -> KnownMicrophone.

        Each sigma is ``core.microphone.isotropic_sigma`` of the track's covariance at ``stamp``, the rule
        the ``microphones`` topic carries too.
        """
        return self.localizer.known(stamp)


def markers_overlap(rig, T, markers, pad_px=12.0):
    """Whether the image footprints (with quiet zone, +``pad_px``) of the first two ``markers`` overlap."""
    from dynarray_ros.vision.marker_pose import marker_object_points
    T_cw = T.compose(rig.base_from_camera).inverse()
    boxes = []
    for name, (R, p) in markers.items():
        size = float(rig.fiducial_mics[name].size or rig.config.fiducials.size) * QUIET_ZONE_FACTOR
        px = rig.camera.project(T_cw.apply(marker_object_points(size) @ R.T + p))
        boxes.append((px.min(axis=0) - pad_px, px.max(axis=0) + pad_px))
    (a0, a1), (b0, b1) = boxes[:2]
    return bool(np.all(a0 < b1) and np.all(b0 < a1))


def bearing(cam, target):
    """Heading (rad) from ``cam`` to ``target`` (each (>= 2,) m) in the horizontal plane."""
    return math.atan2(target[1] - cam[1], target[0] - cam[0])
