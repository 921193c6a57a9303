# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``odom`` pose (nav_msgs/Odometry): read as a stamped world <- base ``Transform``."""

from typing import Tuple

import numpy as np

from dynarray_ros.core.geometry import normalize_quaternion, Transform
from dynarray_ros.ros.codecs.stamps import ConversionError, time_to_ns


def odometry_to_transform(msg) -> Tuple[int, Transform]:
    """
    ``(stamp_ns, T_world_base)`` of a ``nav_msgs/Odometry``.

    The pose maps base-frame points into the world (header) frame. Raises :class:`ConversionError` for
    non-finite values and quaternions that are not (nearly) unit.
    """
    p = msg.pose.pose.position
    q = msg.pose.pose.orientation
    position = np.array([p.x, p.y, p.z], dtype=float)
    if not np.all(np.isfinite(position)):
        raise ConversionError(f'odometry position is not finite: {position.tolist()}')
    try:
        quat = normalize_quaternion([q.x, q.y, q.z, q.w])
    except ValueError as exc:
        raise ConversionError(f'odometry orientation: {exc}') from None
    return time_to_ns(msg.header.stamp), Transform.from_pose(position, quat)
