# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Evaluation scenes: the robot pose places the robot microphones, and the known microphones follow it."""

import math

import numpy as np
import pytest

from dynarray_ros.acoustics.stop_turns import StopTurns, StopTurnSettings
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.evaluation.scenes import random_scene, robot_pose, with_stop_turns


def test_robot_pose_turns_by_the_yaw_and_stands_on_the_floor():
    T = robot_pose(1.0, -2.0, math.pi / 2)
    # 1 m ahead of a robot facing +y is 1 m further along y; a point 1 m up stays 1 m up
    np.testing.assert_allclose(T.apply(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])),
                               [[1.0, -1.0, 0.0], [1.0, -2.0, 1.0]], atol=1e-12)


def test_base_to_world_is_the_robot_pose_at_each_location():
    scene = random_scene(4)
    pts = np.array([[0.1, 0.2, 0.3], [-1.0, 0.5, 1.2]])
    for k in range(scene.n_locations):
        x, y, yaw = scene.robot_poses[k]
        pose = robot_pose(x, y, yaw)
        np.testing.assert_array_equal(scene.base_to_world(k, pts), pose.apply(pts))
        np.testing.assert_array_equal(scene.ego_position(k), pose.apply(scene.ego_noise_offset))


def test_known_microphones_put_the_robot_ones_where_the_scene_renders_them():
    scene = random_scene(2, wireless_sigma=0.01, robot_sigma=0.005)
    for k in range(scene.n_locations):
        robot_only = scene.known_microphones(k, use_wireless=False)
        assert list(robot_only) == list(scene.robot_microphones)
        np.testing.assert_array_equal(np.array([m.position for m in robot_only.values()]),
                                      scene.robot_mic_positions(k))
        assert all(m.sigma == 0.005 for m in robot_only.values())
        known = scene.known_microphones(k)
        assert list(known) == scene.channel_names
        np.testing.assert_array_equal(known['wireless_b'].position, scene.wireless_reported[1])


def test_known_with_wireless_adds_the_given_microphones_after_the_robot_ones():
    scene = random_scene(1)
    seen = KnownMicrophone('wireless_a', 2, [0.5, 0.5, 1.0], 0.02)
    known = scene.known_with_wireless(3, [seen])
    assert list(known) == list(scene.robot_microphones) + ['wireless_a']
    assert known['wireless_a'] is seen
    robot_only = scene.known_microphones(3, use_wireless=False)
    for name in scene.robot_microphones:
        np.testing.assert_array_equal(known[name].position, robot_only[name].position)


def test_stop_turns_split_each_stop_into_headings_at_the_same_place():
    scene = random_scene(3)
    turned = with_stop_turns(scene, StopTurns(StopTurnSettings(headings=2)))
    assert turned.n_locations == 2 * scene.n_locations
    assert turned.packets_per_location * 2 == scene.packets_per_location
    # the recording time and so the source signal are the same
    assert turned.n_locations * turned.location_period_s == pytest.approx(
        scene.n_locations * scene.location_period_s)
    for k in range(scene.n_locations):
        a, b = turned.robot_poses[2 * k], turned.robot_poses[2 * k + 1]
        np.testing.assert_array_equal(a[:2], scene.robot_poses[k, :2])
        np.testing.assert_array_equal(b[:2], scene.robot_poses[k, :2])
        assert math.cos(b[2] - a[2]) == pytest.approx(0.0, abs=1e-12)
        # the pair's axis (base y) turned square: the two axes are orthogonal
        axis_a = np.diff(turned.robot_mic_positions(2 * k), axis=0)[0]
        axis_b = np.diff(turned.robot_mic_positions(2 * k + 1), axis=0)[0]
        assert float(axis_a @ axis_b) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(turned.source_position, scene.source_position)
    assert with_stop_turns(scene, StopTurns()) is scene
    with pytest.raises(ValueError, match='evenly'):
        with_stop_turns(scene, StopTurns(StopTurnSettings(headings=3)))


def test_the_localizer_knows_the_scenes_fan_whether_or_not_it_is_rendered():
    for ego in (None, 2.0):
        scene = random_scene(3, ego_to_ambient_db=ego)
        lags = scene.ego_noise().lags(scene.speed_of_sound)
        # the fan behind the pair is equidistant from both robot microphones, as is its floor image
        assert list(lags) == [('robot_left', 'robot_right')]
        assert lags[('robot_left', 'robot_right')].tolist() == [0.0]
