# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The simulator's sensor outputs as the ROS messages a robot's drivers would publish.

:class:`SensorMessages` turns each output of a
:class:`~dynarray_ros.simulation.sensor_playback.SensorPlayback` into ``(topic, message)`` pairs, stamped
``t0 + t`` (``t0``: the stamp of simulated t = 0, s since the epoch): odometry on ``odom``, packets on
``audio``, images on ``camera_info`` + ``image_raw``, the truth on ``ground_truth/source`` and
``ground_truth/microphones``. The builders of the three sensor messages only the simulator writes
(Odometry, Image, CameraInfo) are here too.
"""

import numpy as np

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from visualization_msgs.msg import MarkerArray

from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
from dynarray_ros.ros.codecs.microphones import microphones_marker_array
from dynarray_ros.ros.codecs.sources import point_stamped
from dynarray_ros.ros.codecs.stamps import seconds_to_time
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


def odometry_msg(stamp, world_frame, base_frame, transform, linear, angular):
    """Build a nav_msgs/Odometry of ``transform`` (world<-base) and body-frame velocity (m/s, rad/s)."""
    msg = Odometry()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = world_frame
    msg.child_frame_id = base_frame
    p, q = transform.translation, transform.quaternion
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = (float(v) for v in p)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    msg.pose.covariance = np.diag(ODOMETRY_POSE_VARIANCES).ravel().tolist()
    msg.twist.twist.linear.x = float(linear)
    msg.twist.twist.angular.z = float(angular)
    return msg


def image_msg(stamp, frame_id, pixels, encoding):
    """Build a sensor_msgs/Image from (h, w) uint8 (mono8, bayer_*8) or (h, w, 3) uint8 BGR pixels."""
    img = np.ascontiguousarray(pixels, dtype=np.uint8)
    if encoding == 'rgb8':
        img = np.ascontiguousarray(img[:, :, ::-1])
    msg = Image()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(img.strides[0])
    msg.data = img.tobytes()
    return msg


def camera_info_msg(stamp, camera):
    """Build a sensor_msgs/CameraInfo of a `CameraModel`."""
    d = camera.to_camera_info_dict()
    msg = CameraInfo()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = d['frame_id']
    msg.width, msg.height = int(d['width']), int(d['height'])
    msg.distortion_model = d['distortion_model']
    msg.d = [float(v) for v in d['d']]
    msg.k = [float(v) for v in d['k']]
    msg.r = [float(v) for v in d['r']]
    msg.p = [float(v) for v in d['p']]
    return msg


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
            return [(ODOMETRY, odometry_msg(self.t0 + output.t, cfg.world_frame, cfg.base_frame, output.pose,
                                            output.linear, output.angular))]
        if isinstance(output, AudioPacket):
            return [(AUDIO, audio_to_pointcloud2(output.frames, self.channel_names, self.t0 + output.start_s,
                                                 cfg.base_frame))]
        stamp = self.t0 + output.t
        if isinstance(output, CameraFrame):
            return [(CAMERA_INFO, camera_info_msg(stamp, self.camera)),
                    (IMAGE, image_msg(stamp, cfg.camera.frame, output.pixels, self.encoding))]
        if isinstance(output, GroundTruth):
            located = [(w.name, w.channel, w.position, TRUTH_SIGMA_M, stamp) for w in output.wireless]
            return [(TRUE_SOURCE, point_stamped(output.source, cfg.world_frame, stamp)),
                    (TRUE_MICROPHONES, microphones_marker_array(located, cfg.world_frame))]
        raise TypeError(f'not a playback output: {output!r}')
