# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The robot pose (world <- base) of a geometry_msgs/Pose, PoseStamped or PoseWithCovarianceStamped.

The readers return ``(stamp_ns, frame_id, Transform)``; the header's ``frame_id`` is the world frame the
pose is given in (``core.odometry_intake`` decides what a node does with it). ``POSE_TYPES`` maps each
value of the nodes' ``pose_type`` parameter to its message class and reader; nav_msgs/Odometry's reader
lives in ``ros.codecs.odometry`` and reads its pose with :func:`pose_to_transform`.
"""

from typing import Optional, Sequence, Tuple

import numpy as np
from geometry_msgs.msg import Pose, PoseStamped, PoseWithCovarianceStamped

from dynarray_ros.core.geometry import normalize_quaternion, Transform
from dynarray_ros.ros.codecs.stamps import ConversionError, header, time_to_ns


def pose_to_transform(pose, what: str = 'pose') -> Transform:
    """
    Read the ``Transform`` of a geometry_msgs/Pose (position in m, unit quaternion).

    Raises :class:`ConversionError` (its message starts with ``what``) for a non-finite position or a
    quaternion that is not (nearly) unit.
    """
    p, q = pose.position, pose.orientation
    return values_to_transform((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), what)


def values_to_transform(position, quaternion, what: str = 'pose') -> Transform:
    """
    Return the ``Transform`` of a pose: ``position`` (x, y, z) m, ``quaternion`` (x, y, z, w).

    Every pose reader's rule: raises :class:`ConversionError` (its message starts with ``what``) for a
    non-finite position or a quaternion that is not (nearly) unit.
    """
    position = np.array(position, dtype=float)
    if not np.all(np.isfinite(position)):
        raise ConversionError(f'{what} position is not finite: {position.tolist()}')
    try:
        quat = normalize_quaternion(quaternion)
    except ValueError as exc:
        raise ConversionError(f'{what} orientation: {exc}') from None
    return Transform.from_pose(position, quat)


def transform_to_pose(transform: Transform) -> Pose:
    """Build the geometry_msgs/Pose of a ``Transform``."""
    pose = Pose()
    p, q = transform.translation, transform.quaternion
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
    o = pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    return pose


def pose_stamped(transform: Transform, world_frame: str, stamp) -> PoseStamped:
    """Build a geometry_msgs/PoseStamped of ``transform`` (world <- base) in ``world_frame`` at ``stamp``."""
    return PoseStamped(header=header(stamp, world_frame), pose=transform_to_pose(transform))


def pose_with_covariance_stamped(transform: Transform, world_frame: str, stamp,
                                 pose_variances: Optional[Sequence[float]] = None
                                 ) -> PoseWithCovarianceStamped:
    """
    Build a geometry_msgs/PoseWithCovarianceStamped of ``transform`` in ``world_frame`` at ``stamp``.

    ``pose_variances``: 6 variances (x, y, z in m^2, roll, pitch, yaw in rad^2) on the covariance's
    diagonal; None leaves it all zero (unknown).
    """
    msg = PoseWithCovarianceStamped(header=header(stamp, world_frame))
    msg.pose.pose = transform_to_pose(transform)
    if pose_variances is not None:
        msg.pose.covariance = np.diag(np.asarray(pose_variances, dtype=float)).ravel().tolist()
    return msg


def pose_stamped_to_transform(msg) -> Tuple[int, str, Transform]:
    """Read ``(stamp_ns, frame_id, T_world_base)`` of a geometry_msgs/PoseStamped."""
    return time_to_ns(msg.header.stamp), msg.header.frame_id, pose_to_transform(msg.pose)


def pose_with_covariance_to_transform(msg) -> Tuple[int, str, Transform]:
    """Read ``(stamp_ns, frame_id, T_world_base)`` of a geometry_msgs/PoseWithCovarianceStamped."""
    return time_to_ns(msg.header.stamp), msg.header.frame_id, pose_to_transform(msg.pose.pose)
