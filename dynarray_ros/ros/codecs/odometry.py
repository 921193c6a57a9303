# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``odom`` pose (nav_msgs/Odometry): built from and read as a stamped world <- base ``Transform``.

`odometry_to_pose` reads a message; `serialized_odometry_to_pose` reads the bytes of a raw subscription
(what a node subscribes to: odometry comes at 30-100 Hz, and rclpy's conversion of every field into
Python objects was about half of the CPU each message cost a node, `bench/executor_cost.py`). It reads
the header and the pose straight from a little-endian plain CDR payload (what Jazzy's default middleware,
Fast DDS, sends from a little-endian machine) and hands any other encapsulation (another middleware's, a
big-endian host's) to rclpy's deserializer; both readers apply `ros.codecs.pose.values_to_transform`'s
checks.
"""

import struct
from typing import Optional, Sequence, Tuple

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from dynarray_ros.core.geometry import Transform
from dynarray_ros.ros.codecs.pose import pose_to_transform, transform_to_pose, values_to_transform
from dynarray_ros.ros.codecs.stamps import ConversionError, header, NS_PER_S, time_to_ns

#: encapsulation id of a little-endian plain CDR (XCDR1) payload, its first 2 bytes
CDR_LE = b'\x00\x01'
#: bytes of the encapsulation header; CDR alignment counts from its end
_ENCAPSULATION = 4
_STAMP_AND_LENGTH = struct.Struct('<iII')   # header.stamp sec, nanosec; header.frame_id length
_LENGTH = struct.Struct('<I')
_POSE = struct.Struct('<7d')                # position x, y, z; orientation x, y, z, w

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


def serialized_odometry_to_pose(data: bytes) -> Tuple[int, str, Transform]:
    """
    Read ``(stamp_ns, frame_id, T_world_base)`` of a serialized nav_msgs/Odometry (a raw subscription's).

    The same values as `odometry_to_pose` reads from the message.

    Raises :class:`ros.codecs.stamps.ConversionError` for a truncated payload, a frame name that is not
    UTF-8, non-finite values and quaternions that are not (nearly) unit.
    """
    data = bytes(data)
    if data[:2] != CDR_LE:
        try:
            msg = deserialize_message(data, Odometry)
        except Exception as exc:  # noqa: BLE001 - the middleware's own error types
            raise ConversionError(f'odometry payload could not be deserialized: {exc}') from None
        return odometry_to_pose(msg)
    body = memoryview(data)[_ENCAPSULATION:]
    try:
        sec, nanosec, n_frame = _STAMP_AND_LENGTH.unpack_from(body, 0)
        start = _STAMP_AND_LENGTH.size
        if n_frame < 1 or start + n_frame > len(body):   # the length counts the terminating NUL
            raise ConversionError(f'odometry frame_id length {n_frame} does not fit the payload')
        frame_id = bytes(body[start:start + n_frame - 1]).decode('utf-8')
        at = _aligned(start + n_frame, 4)
        (n_child,) = _LENGTH.unpack_from(body, at)
        values = _POSE.unpack_from(body, _aligned(at + _LENGTH.size + n_child, 8))
    except struct.error:
        raise ConversionError(f'odometry payload of {len(data)} bytes is truncated') from None
    except UnicodeDecodeError as exc:
        raise ConversionError(f'odometry frame_id is not UTF-8: {exc}') from None
    return sec * NS_PER_S + nanosec, frame_id, values_to_transform(values[:3], values[3:], 'odometry')


def _aligned(offset: int, size: int) -> int:
    """``offset`` rounded up to a multiple of ``size`` (CDR aligns each primitive to its own size)."""
    return (offset + size - 1) // size * size
