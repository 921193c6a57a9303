# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.microphone: the one uncertainty rule and the robot-plus-wireless glue."""

import math

import numpy as np
import pytest

from dynarray_ros.core.geometry import Transform
from dynarray_ros.core.microphone import isotropic_sigma, KnownMicrophone, robot_and_wireless


def test_isotropic_sigma_is_the_worst_direction():
    q = np.array([0.2, -0.1, 0.3, 0.9])
    R = Transform.from_pose([0, 0, 0], q / np.linalg.norm(q)).rotation
    C = R @ np.diag([0.01 ** 2, 0.02 ** 2, 0.05 ** 2]) @ R.T
    assert isotropic_sigma(C) == pytest.approx(0.05, rel=1e-12)
    assert isotropic_sigma(np.zeros((3, 3))) == 0.0
    assert isotropic_sigma(-1e-30 * np.eye(3)) == 0.0  # rounding below zero is no uncertainty
    with pytest.raises(ValueError, match='shape'):
        isotropic_sigma(np.eye(2))
    m = KnownMicrophone.from_covariance('w', 3, [1.0, 2.0, 0.5], C)
    assert (m.name, m.channel, m.sigma) == ('w', 3, isotropic_sigma(C))


def test_robot_and_wireless_places_the_robot_by_the_pose():
    robot = [('left', 0, np.array([0.1, 0.2, 0.3])), ('right', 1, np.array([0.1, -0.2, 0.3]))]
    yaw = 0.5
    pose = Transform(np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                               [0, 0, 1.0]]), np.array([2.0, -1.0, 0.0]))
    wireless = [KnownMicrophone('w0', 2, [3.0, 3.0, 1.0], 0.01)]
    known = robot_and_wireless(robot, pose, 0.005, wireless)
    assert list(known) == ['left', 'right', 'w0']
    np.testing.assert_array_equal(known['left'].position, pose.apply(robot[0][2]))
    assert known['right'].channel == 1 and known['right'].sigma == 0.005
    assert known['w0'] is wireless[0]
    # no pose (no odometry): only the wireless microphones are known
    assert list(robot_and_wireless(robot, None, 0.005, wireless)) == ['w0']
    assert robot_and_wireless([], pose, 0.005) == {}
    # a wireless entry of a robot microphone's name replaces it
    moved = KnownMicrophone('left', 0, [0.0, 0.0, 0.0], 0.1)
    assert robot_and_wireless(robot, pose, 0.005, [moved])['left'] is moved
