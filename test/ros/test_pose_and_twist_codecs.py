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
from dynarray_ros.ros.codecs.odometry import odometry_to_pose, transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.pose import (pose_stamped, pose_stamped_to_transform,  # noqa: E402
                                          pose_with_covariance_stamped, pose_with_covariance_to_transform)
from dynarray_ros.ros.codecs.stamps import ConversionError, time_to_ns  # noqa: E402
from dynarray_ros.ros.codecs.twist import cmd_vel_type, velocity_command, velocity_of  # noqa: E402
from dynarray_ros.ros.pose_input import POSE_TYPE, POSE_TYPES  # noqa: E402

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
