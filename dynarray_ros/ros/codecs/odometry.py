# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``odom`` pose (nav_msgs/Odometry): built from and read as a stamped world <- base ``Transform``."""

from typing import Optional, Sequence, Tuple

import numpy as np
from nav_msgs.msg import Odometry

from dynarray_ros.core.geometry import normalize_quaternion, Transform
from dynarray_ros.ros.codecs.stamps import ConversionError, header, time_to_ns

#: pose covariance axes, in the message's order
POSE_AXES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')


def transform_to_odometry(transform: Transform, linear: float, angular: float, world_frame: str,
                          base_frame: str, stamp,
                          pose_variances: Optional[Sequence[float]] = None) -> Odometry:
    """
    Build a ``nav_msgs/Odometry`` of ``transform`` (world <- base) and the body-frame velocity.

    Parameters
    ----------
    transform : core.geometry.Transform
        The pose: base-frame points into the world (header) frame.
    linear, angular : float
        Forward speed (m/s, twist linear x) and turn rate (rad/s, twist angular z).
    world_frame, base_frame : str
        Header frame and child frame.
    stamp : Time, int ns or float s
        Time of the pose.
    pose_variances : sequence of 6 float or None
        Variances of `POSE_AXES` (m^2, rad^2), the diagonal of the pose covariance; None leaves the
        covariance all zero (unknown).

    """
    msg = Odometry(header=header(stamp, world_frame), child_frame_id=base_frame)
    p, q = transform.translation, transform.quaternion
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = (float(v) for v in p)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    if pose_variances is not None:
        msg.pose.covariance = np.diag(np.asarray(pose_variances, dtype=float)).ravel().tolist()
    msg.twist.twist.linear.x = float(linear)
    msg.twist.twist.angular.z = float(angular)
    return msg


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
