# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``camera_info`` (sensor_msgs/CameraInfo): built from a camera model, read into a plain dict."""

from sensor_msgs.msg import CameraInfo

from dynarray_ros.ros.codecs.stamps import header, time_to_ns


def camera_to_camera_info(camera, stamp) -> CameraInfo:
    """
    Build a ``sensor_msgs/CameraInfo`` of a ``vision.camera_model.CameraModel``.

    The values are those of ``camera.to_camera_info_dict()`` (size px, ``k``, ``d``, ``r``, ``p``, the
    distortion model and the optical frame); ``stamp`` (Time, int ns or float s) is the image's.
    """
    d = camera.to_camera_info_dict()
    return CameraInfo(header=header(stamp, d['frame_id']), width=int(d['width']), height=int(d['height']),
                      distortion_model=d['distortion_model'], d=[float(v) for v in d['d']],
                      k=[float(v) for v in d['k']], r=[float(v) for v in d['r']],
                      p=[float(v) for v in d['p']])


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
