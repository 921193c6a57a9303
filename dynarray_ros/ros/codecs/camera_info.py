# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``camera_info`` (sensor_msgs/CameraInfo): read into the plain dict ``CameraModel`` takes."""

from dynarray_ros.ros.codecs.stamps import time_to_ns


def camera_info_to_dict(msg) -> dict:
    """
    Plain dict of a ``sensor_msgs/CameraInfo`` for ``CameraModel.from_camera_info``.

    Keys: ``width``, ``height`` (px), ``k`` (9,), ``d`` (n,), ``r`` (9,), ``p`` (12,) as float lists,
    ``distortion_model``, ``frame_id``, ``stamp_ns`` (int).
    """
    return {'width': int(msg.width), 'height': int(msg.height),
            'k': [float(v) for v in msg.k], 'd': [float(v) for v in msg.d],
            'r': [float(v) for v in msg.r], 'p': [float(v) for v in msg.p],
            'distortion_model': str(msg.distortion_model), 'frame_id': str(msg.header.frame_id),
            'stamp_ns': time_to_ns(msg.header.stamp)}
