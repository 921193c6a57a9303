# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""ros.codecs.pose and ros.codecs.twist: the robot pose of each pose message, and the cmd_vel command."""

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

from dynarray_ros.core.geometry import Transform  # noqa: E402
from dynarray_ros.ros.codecs import odometry as odometry_codec  # noqa: E402
from dynarray_ros.ros.codecs.odometry import (CDR_LE, odometry_to_pose,  # noqa: E402
                                              serialized_odometry_to_pose, transform_to_odometry)
from dynarray_ros.ros.codecs.pose import (pose_stamped, pose_stamped_to_transform,  # noqa: E402
                                          pose_with_covariance_stamped, pose_with_covariance_to_transform)
from dynarray_ros.ros.codecs.stamps import ConversionError, time_to_ns  # noqa: E402
from dynarray_ros.ros.codecs.twist import cmd_vel_type, velocity_command, velocity_of  # noqa: E402
from dynarray_ros.ros.pose_input import POSE_TYPE, POSE_TYPES, SERIALIZED_READERS  # noqa: E402

YAW = 2.5
POSE = Transform.from_pose([1.5, -0.25, 0.1], [0.0, 0.0, math.sin(YAW / 2), math.cos(YAW / 2)])


def _same(a, b):
    np.testing.assert_array_equal(a.translation, b.translation)
    np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-15)


@pytest.mark.parametrize('build,read', [
    (lambda: pose_stamped(POSE, 'map', 100.25), pose_stamped_to_transform),
    (lambda: pose_with_covariance_stamped(POSE, 'map', 100.25, (1e-4, 1e-4, 1e-6, 1e-6, 1e-6, 1e-3)),
     pose_with_covariance_to_transform),
    (lambda: transform_to_odometry(POSE, 0.0, 0.0, 'map', 'base_link', 100.25), odometry_to_pose)])
def test_each_pose_message_gives_stamp_frame_and_transform(build, read):
    stamp_ns, frame, transform = read(build())
    assert stamp_ns == 100_250_000_000 and frame == 'map'
    _same(transform, POSE)


def test_pose_covariance_diagonal_and_bad_poses_refused():
    msg = pose_with_covariance_stamped(POSE, 'map', 1.0, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    np.testing.assert_array_equal(np.diag(np.reshape(msg.pose.covariance, (6, 6))), [1, 2, 3, 4, 5, 6])
    assert not any(pose_with_covariance_stamped(POSE, 'map', 1.0).pose.covariance)
    bad = pose_stamped(POSE, 'map', 1.0)
    bad.pose.position.x = math.nan
    with pytest.raises(ConversionError, match='pose position is not finite'):
        pose_stamped_to_transform(bad)
    bad = pose_with_covariance_stamped(POSE, 'map', 1.0)
    bad.pose.pose.orientation.w *= 2.0
    with pytest.raises(ConversionError, match='pose orientation: .*not a unit quaternion'):
        pose_with_covariance_to_transform(bad)


def test_pose_types_name_a_message_class_and_its_reader():
    assert POSE_TYPE.default == 'odometry' and POSE_TYPE.read_only
    assert POSE_TYPE.choices == ('odometry', 'pose_with_covariance', 'pose')
    assert [cls for cls, _ in POSE_TYPES.values()] == [Odometry, PoseWithCovarianceStamped, PoseStamped]
    assert SERIALIZED_READERS == {'odometry': serialized_odometry_to_pose}


def test_velocity_command_stamped_and_plain():
    stamped = velocity_command(0.2, -0.5, True, 7.5, 'base_link')
    assert isinstance(stamped, TwistStamped) and cmd_vel_type(True) is TwistStamped
    assert stamped.header.frame_id == 'base_link' and time_to_ns(stamped.header.stamp) == 7_500_000_000
    assert velocity_of(stamped) == (0.2, -0.5)
    plain = velocity_command(0.2, -0.5, False)
    assert type(plain) is Twist and cmd_vel_type(False) is Twist
    assert velocity_of(plain) == (0.2, -0.5)
    t = plain
    assert (t.linear.y, t.linear.z, t.angular.x, t.angular.y) == (0.0, 0.0, 0.0, 0.0)


def test_serialized_odometry_reads_as_the_message_for_every_frame_name_length():
    from rclpy.serialization import serialize_message
    rng = np.random.default_rng(4)
    for n in range(12):   # frame names of every length modulo the 4- and 8-byte alignments
        for child in ('', 'b', 'base_link', 'base_footprint_x'):
            q = rng.normal(size=4)
            pose = Transform.from_pose(rng.normal(size=3), q / np.linalg.norm(q))
            msg = transform_to_odometry(pose, 0.3, -0.1, 'o' * n, child, 1_234.5 + n,
                                        pose_variances=(1e-4,) * 6)
            data = serialize_message(msg)
            assert data[:2] == CDR_LE
            stamp_ns, frame, transform = serialized_odometry_to_pose(data)
            assert (stamp_ns, frame) == odometry_to_pose(msg)[:2]
            np.testing.assert_array_equal(transform.translation, odometry_to_pose(msg)[2].translation)
            np.testing.assert_allclose(transform.rotation, pose.rotation, atol=1e-12)


def test_serialized_odometry_refuses_bad_payloads_and_defers_other_encapsulations():
    from rclpy.serialization import serialize_message
    msg = transform_to_odometry(POSE, 0.0, 0.0, 'odom', 'base_link', 5.0)
    data = serialize_message(msg)
    for cut in (3, 10, 30, 60):
        with pytest.raises(ConversionError, match='truncated|does not fit'):
            serialized_odometry_to_pose(data[:cut])
    msg.pose.pose.orientation.w *= 2.0
    with pytest.raises(ConversionError, match='odometry orientation: .*not a unit quaternion'):
        serialized_odometry_to_pose(serialize_message(msg))
    msg.pose.pose.orientation.w /= 2.0
    msg.pose.pose.position.y = math.inf
    with pytest.raises(ConversionError, match='odometry position is not finite'):
        serialized_odometry_to_pose(serialize_message(msg))
    bad_name = bytearray(data)
    bad_name[16] = 0xff                      # the first byte of 'odom'
    with pytest.raises(ConversionError, match='not UTF-8'):
        serialized_odometry_to_pose(bytes(bad_name))
    with pytest.raises(ConversionError, match='could not be deserialized'):
        serialized_odometry_to_pose(b'\x00\x07' + b'\xff' * 3)   # another encapsulation, and garbage


def test_serialized_odometry_of_another_encapsulation_is_read_by_the_middleware(monkeypatch):
    msg = transform_to_odometry(POSE, 0.0, 0.0, 'odom', 'base_link', 5.0)
    seen = []
    monkeypatch.setattr(odometry_codec, 'deserialize_message', lambda data, cls: seen.append(data) or msg)
    payload = b'\x00\x00\x00\x00' + b'\x01' * 40       # big-endian CDR: not read here
    stamp_ns, frame, transform = serialized_odometry_to_pose(payload)
    assert seen == [payload] and (stamp_ns, frame) == (5_000_000_000, 'odom')
    _same(transform, POSE)
