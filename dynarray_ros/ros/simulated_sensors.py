# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The simulator's sensor outputs as the ROS messages a robot's drivers would publish.

:class:`SensorMessages` turns each output of a
:class:`~dynarray_ros.simulation.sensor_playback.SensorPlayback` into ``(topic, message)`` pairs, stamped
``t0 + t`` (``t0``: the stamp of simulated t = 0, s since the epoch): odometry on ``odom``, packets on
``audio``, images on ``camera_info`` + ``image_raw``, the truth on ``ground_truth/source`` and
``ground_truth/microphones``. Each message is built by its codec in ``ros.codecs``; what is the
simulator's own is which output goes to which topic and the uncertainties it claims.
"""

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from visualization_msgs.msg import MarkerArray

from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info
from dynarray_ros.ros.codecs.image import pixels_to_image
from dynarray_ros.ros.codecs.microphones import microphones_marker_array
from dynarray_ros.ros.codecs.odometry import transform_to_odometry
from dynarray_ros.ros.codecs.sources import point_stamped
from dynarray_ros.simulation.sensor_playback import AudioPacket, CameraFrame, GroundTruth, OdometrySample

AUDIO, IMAGE, CAMERA_INFO, ODOMETRY = 'audio', 'image_raw', 'camera_info', 'odom'
TRUE_SOURCE, TRUE_MICROPHONES = 'ground_truth/source', 'ground_truth/microphones'
MESSAGE_TYPES = {AUDIO: PointCloud2, IMAGE: Image, CAMERA_INFO: CameraInfo, ODOMETRY: Odometry,
                 TRUE_SOURCE: PointStamped, TRUE_MICROPHONES: MarkerArray}
# ground_truth/microphones spheres: 1 cm across (3 sigma), as exact as a marker can show
TRUTH_SIGMA_M = 0.01 / 3.0
# variances of the simulated odometry (x, y, z, roll, pitch, yaw): it is exact, so tiny, and smaller still
# for the axes a ground robot does not move along
ODOMETRY_POSE_VARIANCES = (1e-6, 1e-6, 1e-9, 1e-9, 1e-9, 1e-6)


class SensorMessages:
    """
    ``(topic, message)`` pairs of playback outputs (see the module docstring).

    Parameters
    ----------
    config : ArrayConfig
        Frames (world, base, camera).
    camera : CameraModel
        The simulated camera (its CameraInfo).
    channel_names : sequence of str
        Field names of the audio packets, in channel order.
    encoding : str
        Image encoding.
    t0 : float
        Stamp of simulated t = 0, s since the epoch.

    """

    def __init__(self, config, camera, channel_names, encoding, t0):
        self.config = config
        self.camera = camera
        self.channel_names = list(channel_names)
        self.encoding = encoding
        self.t0 = float(t0)

    def of(self, output):
        """Return the messages of an `OdometrySample`, `AudioPacket`, `CameraFrame` or `GroundTruth`."""
        cfg = self.config
        if isinstance(output, OdometrySample):
            return [(ODOMETRY, transform_to_odometry(output.pose, output.linear, output.angular,
                                                     cfg.world_frame, cfg.base_frame, self.t0 + output.t,
                                                     ODOMETRY_POSE_VARIANCES))]
        if isinstance(output, AudioPacket):
            return [(AUDIO, audio_to_pointcloud2(output.frames, self.channel_names, self.t0 + output.start_s,
                                                 cfg.base_frame))]
        stamp = self.t0 + output.t
        if isinstance(output, CameraFrame):
            return [(CAMERA_INFO, camera_to_camera_info(self.camera, stamp)),
                    (IMAGE, pixels_to_image(output.pixels, self.encoding, cfg.camera.frame, stamp))]
        if isinstance(output, GroundTruth):
            located = [(w.name, w.channel, w.position, TRUTH_SIGMA_M, stamp) for w in output.wireless]
            return [(TRUE_SOURCE, point_stamped(output.source, cfg.world_frame, stamp)),
                    (TRUE_MICROPHONES, microphones_marker_array(located, cfg.world_frame))]
        raise TypeError(f'not a playback output: {output!r}')
