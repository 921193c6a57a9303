# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``odom`` pose (nav_msgs/Odometry): built from and read as a stamped world <- base ``Transform``."""

from typing import Optional, Sequence, Tuple

import numpy as np
from nav_msgs.msg import Odometry

from dynarray_ros.core.geometry import Transform
from dynarray_ros.ros.codecs.pose import pose_to_transform, transform_to_pose
from dynarray_ros.ros.codecs.stamps import header, time_to_ns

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
    msg.pose.pose = transform_to_pose(transform)
    if pose_variances is not None:
        msg.pose.covariance = np.diag(np.asarray(pose_variances, dtype=float)).ravel().tolist()
    msg.twist.twist.linear.x = float(linear)
    msg.twist.twist.angular.z = float(angular)
    return msg


def odometry_to_transform(msg) -> Tuple[int, Transform]:
    """
    ``(stamp_ns, T_world_base)`` of a ``nav_msgs/Odometry``.

    The pose maps base-frame points into the world (header) frame. Raises
    :class:`ros.codecs.stamps.ConversionError` for non-finite values and quaternions that are not (nearly)
    unit.
    """
    return time_to_ns(msg.header.stamp), pose_to_transform(msg.pose.pose, 'odometry')


def odometry_to_pose(msg) -> Tuple[int, str, Transform]:
    """Read ``(stamp_ns, frame_id, T_world_base)`` of a ``nav_msgs/Odometry`` (as `ros.codecs.pose` does)."""
    stamp_ns, transform = odometry_to_transform(msg)
    return stamp_ns, msg.header.frame_id, transform
