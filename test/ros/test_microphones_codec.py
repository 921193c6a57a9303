# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``microphones`` codec: the node path weights microphone pairs like the ROS-free path."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from dynarray_ros.acoustics.source_localization import SourceLocalizer  # noqa: E402
from dynarray_ros.acoustics.wireless_microphones import WirelessMicrophoneStore  # noqa: E402
from dynarray_ros.core.array_config import load_array_config  # noqa: E402
from dynarray_ros.core.geometry import Transform  # noqa: E402
from dynarray_ros.core.microphone import isotropic_sigma, robot_and_wireless  # noqa: E402
from dynarray_ros.ros.codecs.microphones import (  # noqa: E402
    CLEAR, decode_microphone_marker, LOCATED, LOST, lost_marker, microphone_marker, microphone_markers,
    SIGMAS_PER_DIAMETER)
from dynarray_ros.vision.mic_tracking import MicrophoneTracker  # noqa: E402

STAMP = 100.0
ROBOT_SIGMA = 0.005


def _tracked(config):
    """A tracker that located every wireless microphone once, each with its own anisotropic covariance."""
    wireless = [m for m in config.microphones if m.mount == 'fiducial']
    tracker = MicrophoneTracker(channels={m.name: m.channel for m in wireless})
    rng = np.random.default_rng(3)
    for i, m in enumerate(wireless):
        A = rng.normal(size=(3, 3)) * 0.01 * (i + 1)
        tracker.observe(m.name, STAMP, rng.uniform(-2, 2, size=3) + [0, 0, 2.0], A @ A.T + 1e-6 * np.eye(3))
    return tracker


def test_node_path_and_ros_free_path_give_the_same_pair_weights():
    config = load_array_config()
    robot = [(m.name, m.channel, m.position) for m in config.microphones if m.mount == 'robot']
    pose = Transform.from_pose([0.5, -0.3, 0.0], [0.0, 0.0, np.sin(0.2), np.cos(0.2)])
    tracker = _tracked(config)
    # ROS-free (scenes, experiments, demo --core-only): the tracker's KnownMicrophone
    ros_free = robot_and_wireless(robot, pose, ROBOT_SIGMA, tracker.known(STAMP).values())
    # node path: mic_localizer writes the topic, the fusion node reads it into its store
    msg = MarkerArray(markers=[
        microphone_marker(n, t.channel, t.position, isotropic_sigma(t.covariance), config.world_frame, STAMP)
        for n, t in tracker.tracks.items()])
    store = WirelessMicrophoneStore()
    for m in microphone_markers(msg):
        d = decode_microphone_marker(m)
        store.add(d.name, d.channel, d.stamp_ns * 1e-9, d.position, d.sigma)
    node = robot_and_wireless(robot, pose, ROBOT_SIGMA, store.at(STAMP, 2.0).values())
    names = config.names
    assert list(ros_free) == list(node) and sorted(node) == sorted(names)
    free_sigmas = np.array([ros_free[n].sigma for n in names])
    node_sigmas = np.array([node[n].sigma for n in names])
    # the 3-sigma diameter is a float64: the sigma comes back to within one rounding of *3 and /3
    np.testing.assert_allclose(node_sigmas, free_sigmas, rtol=4e-16, atol=0)
    assert np.all(free_sigmas[len(robot):] > ROBOT_SIGMA)
    likelihood = SourceLocalizer.from_config(config).likelihood
    frames = np.random.default_rng(0).normal(size=(len(names), config.packet_samples))
    weights = []
    for known in (ros_free, node):
        positions = np.array([known[n].position for n in names])
        likelihood.compute(frames, names, positions, np.array([known[n].sigma for n in names]))
        weights.append(likelihood.last_pair_weights.copy())
    assert weights[0].shape == (len(names) * (len(names) - 1) // 2,)
    np.testing.assert_allclose(weights[1], weights[0], rtol=1e-15, atol=0)
    assert weights[0].min() < weights[0].max()  # the wireless pairs weigh less: the test can tell


def test_markers_carry_one_isotropic_sigma_and_deletions():
    m = microphone_marker('w', 4, [1.0, 2.0, 3.0], 0.02, 'odom', 5_000_000_000)
    assert m.scale.x == m.scale.y == m.scale.z == SIGMAS_PER_DIAMETER * 0.02
    d = decode_microphone_marker(m)
    assert (d.kind, d.name, d.channel, d.stamp_ns, d.frame_id) == (LOCATED, 'w', 4, 5_000_000_000, 'odom')
    assert d.sigma == pytest.approx(0.02, rel=1e-15)
    m.scale.y = 0.3  # an ellipsoid of another publisher: read by its largest axis
    assert decode_microphone_marker(m).sigma == pytest.approx(0.1)
    gone = decode_microphone_marker(lost_marker('w', 4, 'odom', 6.0))
    assert (gone.kind, gone.name, gone.position) == (LOST, 'w', None)
    assert decode_microphone_marker(Marker(ns='microphones', action=Marker.DELETEALL)).kind == CLEAR
    other = MarkerArray(markers=[Marker(ns='sources'), m])
    assert list(microphone_markers(other)) == [m]


def test_microphone_entries_read_at_most_the_limit_and_count_the_rest():
    from dynarray_ros.ros.codecs.microphones import microphone_entries
    msg = MarkerArray(markers=[microphone_marker(f'm{i}', i, [float(i), 0.0, 1.0], 0.01, 'odom', 0.0)
                               for i in range(10)])
    bad = microphone_marker('nan', 99, [0.0, 0.0, 0.0], 0.01, 'odom', 0.0)
    bad.pose.position.x = float('nan')
    msg.markers.insert(1, bad)
    entries, stamps, ignored = microphone_entries(msg, 4)
    assert ignored == 7 and len(entries) == 4 and stamps == {0}
    assert entries[0][:5] == (LOCATED, 'm0', 0, 0.0, 'odom') and np.allclose(entries[0][5], [0, 0, 1])
    assert entries[1] == ('bad', 'nan', 99, 0.0, 'odom')
    assert microphone_entries(msg, 100)[2] == 0


def test_a_huge_marker_array_is_refused_unread_and_a_small_one_read_in_bounded_time():
    import time
    from rclpy.serialization import serialize_message
    from dynarray_ros.ros.codecs.microphones import read_microphones
    huge = MarkerArray(markers=[microphone_marker('m', 2, [0.0, 0.0, 1.0], 0.01, 'odom', 0.0)
                                for _ in range(10000)])
    data = serialize_message(huge)
    start = time.perf_counter()
    entries, stamps, problem = read_microphones(data, 256)
    assert entries == [] and 'refused unread' in problem and time.perf_counter() - start < 0.1
    small = MarkerArray(markers=huge.markers[:300])
    entries, _, problem = read_microphones(serialize_message(small), 256)
    assert len(entries) == 256
    assert problem == 'microphones MarkerArray: 44 markers beyond max_markers (256) ignored'
    entries, _, problem = read_microphones(serialize_message(MarkerArray(markers=huge.markers[:3])), 256)
    assert len(entries) == 3 and problem == ''
