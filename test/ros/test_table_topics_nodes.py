# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The outputs made for other nodes, through the installed nodes over DDS.

``mic_localizer`` publishes ``microphone_table`` (fields, types, frame, the image's stamp, the full
covariance, the age since the last sighting). ``source_localizer`` localizes the default scenario's source
from ``microphone_table`` alone (no MarkerArray), publishes ``source_pose`` and ``source_table`` (fields,
types, frame, the packet's stamp, ids kept across updates), ignores markers once a table arrived (counted)
and still works from the ``microphones`` MarkerArray when no table comes.
"""

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.image import pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.microphone_table import (  # noqa: E402
    microphone_table, microphone_table_rows, MicrophoneRow)
from dynarray_ros.ros.codecs.microphones import microphones_marker_array  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.source_table import source_table_rows  # noqa: E402
from dynarray_ros.ros.codecs.sources import ORIENTATION_VARIANCE, source_pose_to_position  # noqa: E402
from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

T0 = 4_000_000.0  # s: an old recording's stamps
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
SL, ML = 'source_localizer', 'mic_localizer'
#: m: the standing robot's four microphones place the scenario's source this close (0.12 m measured)
TOLERANCE_M = 0.25
#: the covariance the test's table claims for each wireless microphone, m^2: long along y, correlated
WIRELESS_COV = np.array([[1e-4, 5e-5, 0.0], [5e-5, 4e-4, 0.0], [0.0, 0.0, 1e-4]])
PACKETS = 6


class Graph:
    """A test node with the diagnostics of the nodes under test and whatever else it subscribes."""

    def __init__(self, ros_node, name):
        self.node, self.spin_until = ros_node(name)
        self.diag, self.got = {}, {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.name.split(': ')[-1]] = diagnostic_values(s)

    def listen(self, topic, msg_type):
        self.got[topic] = []
        self.node.create_subscription(msg_type, topic, self.got[topic].append, RELIABLE)

    def count(self, who, key):
        return int(float(self.diag.get(who, {}).get(key, 0)))

    def settle(self, seconds):
        self.spin_until(lambda: False, seconds)


def _connected(pubs):
    return all(p.get_subscription_count() > 0 for p in pubs.values())


def _fusion(ros_process, graph):
    # extraction after every packet: the outputs of each packet are checked by its stamp
    proc = ros_process(SL, {'odom_wait': 5.0, 'diagnostics_period': 0.2, 'warning_period': 0.0,
                            'evidence_period': 100.0, 'extraction.period': 0.0})
    for topic, typ in (('source', PointStamped), ('source_pose', PoseWithCovarianceStamped),
                       ('source_table', PointCloud2)):
        graph.listen(topic, typ)
    pubs = {t: graph.node.create_publisher(c, t, RELIABLE) for t, c in
            (('audio', PointCloud2), ('odom', Odometry), ('microphone_table', PointCloud2),
             ('microphones', MarkerArray))}
    assert graph.spin_until(lambda: SL in graph.diag and _connected(pubs), 40.0), proc.log()
    return proc, pubs


def _feed(graph, pubs, world, send_microphones):
    """Odometry over the packets, the microphones (by ``send_microphones``), then PACKETS packets."""
    cfg = world.config
    period = cfg.packet_samples / cfg.sample_rate
    for t in T0 + np.arange(-0.5, PACKETS * period + 1.0, 0.05):
        pubs['odom'].publish(transform_to_odometry(world.base_transform(), 0.0, 0.0, 'odom', 'base_link', t))
    send_microphones(T0 - 0.1)
    graph.settle(0.5)
    stamps = []
    for k in range(PACKETS):
        t = T0 + k * period
        frames = world.render_audio(k * period, cfg.packet_samples)
        pubs['audio'].publish(audio_to_pointcloud2(frames, world.channel_names, t, cfg.base_frame))
        stamps.append(time_to_ns(seconds_to_time(t)))
    assert graph.spin_until(lambda: len(graph.got['source_table']) >= PACKETS, 60.0), graph.diag.get(SL)
    return stamps


def _truth(world):
    return np.asarray(world.scenario.source.position, dtype=float)


def test_table_alone_localizes_and_the_outputs_follow_their_contract(ros_process, ros_node, world):
    graph = Graph(ros_node, 'table_topics_fusion')
    proc, pubs = _fusion(ros_process, graph)

    def table(t):
        rows = [MicrophoneRow(m.channel, np.asarray(m.position, float), WIRELESS_COV, 0.0)
                for m in world.scenario.wireless]
        pubs['microphone_table'].publish(microphone_table(rows, 'odom', t))
    stamps = _feed(graph, pubs, world, table)
    assert graph.count(SL, 'microphone tables') == 1 and graph.count(SL, 'microphone observations') == 2
    # source_pose: the best source at the packet's stamp, its covariance, an unknown orientation
    poses = graph.got['source_pose']
    assert len(poses) == PACKETS and all(p.header.frame_id == 'odom' for p in poses)
    assert [time_to_ns(p.header.stamp) for p in poses] == stamps
    _, position, cov = source_pose_to_position(poses[-1])
    assert np.linalg.norm(position - _truth(world)) < TOLERANCE_M, (position, proc.log())
    assert np.all(np.linalg.eigvalsh(cov) > 0) and np.trace(cov) < 1.0
    full = np.array(poses[-1].pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(full[3:, 3:], np.eye(3) * ORIENTATION_VARIANCE)
    last_point = graph.got['source'][-1].point
    np.testing.assert_allclose(position, [last_point.x, last_point.y, last_point.z])
    # source_table: the documented fields and types, the packet's stamp, the best source first
    tables = graph.got['source_table']
    types = {f.name: f.datatype for f in tables[-1].fields}
    assert [f.name for f in tables[-1].fields] == ['x', 'y', 'z', 'id', 'log_likelihood', 'margin', 'score',
                                                   'level_db', 'n_cells', 'cov_xx', 'cov_xy', 'cov_xz',
                                                   'cov_yy', 'cov_yz', 'cov_zz']
    assert types['id'] == types['n_cells'] == PointField.UINT32
    assert all(t == PointField.FLOAT32 for n, t in types.items() if n not in ('id', 'n_cells'))
    assert all(t.header.frame_id == 'odom' for t in tables)
    assert [time_to_ns(t.header.stamp) for t in tables] == stamps
    rows = [source_table_rows(t) for t in tables]
    assert all(1 <= len(r) <= 10 for r in rows)   # max_sources 10 (node default)
    np.testing.assert_allclose(rows[-1][0].position, position, atol=1e-5)
    np.testing.assert_allclose(rows[-1][0].covariance, cov, rtol=1e-5)
    assert rows[-1][0].score > 0.0 and rows[-1][0].relative_margin >= 0.0   # the best: margin >= 0
    assert math.isfinite(rows[-1][0].level_db)                      # its level was measured
    # the best source keeps its id from update to update
    assert len({r[0].id for r in rows}) == 1, [[(x.id, x.position.round(2).tolist()) for x in r]
                                               for r in rows]
    # markers now move nothing: counted as ignored
    pubs['microphones'].publish(microphones_marker_array(
        [(m.name, m.channel, np.zeros(3), 0.01, T0) for m in world.scenario.wireless], 'odom'))
    assert graph.spin_until(lambda: graph.count(SL, 'microphones markers ignored') == 1, 10.0), \
        graph.diag[SL]
    assert graph.count(SL, 'microphone observations') == 2


def test_markers_alone_still_localize(ros_process, ros_node, world):
    graph = Graph(ros_node, 'table_topics_markers')
    proc, pubs = _fusion(ros_process, graph)

    def markers(t):
        located = [(m.name, m.channel, np.asarray(m.position, float), 0.01, t)
                   for m in world.scenario.wireless]
        pubs['microphones'].publish(microphones_marker_array(located, 'odom'))
    _feed(graph, pubs, world, markers)
    assert graph.count(SL, 'microphone tables') == 0 and graph.count(SL, 'microphone observations') == 2
    _, position, _ = source_pose_to_position(graph.got['source_pose'][-1])
    assert np.linalg.norm(position - _truth(world)) < TOLERANCE_M, (position, proc.log())


def test_mic_localizer_publishes_the_microphone_table(ros_process, ros_node, world):
    proc = ros_process(ML, {'diagnostics_period': 0.2, 'warning_period': 0.0})
    graph = Graph(ros_node, 'table_topics_camera')
    graph.listen('microphone_table', PointCloud2)
    pubs = {t: graph.node.create_publisher(c, t, RELIABLE) for t, c in
            (('odom', Odometry), ('image_raw', Image), ('camera_info', CameraInfo))}
    assert graph.spin_until(lambda: ML in graph.diag and _connected(pubs), 40.0), proc.log()
    for t in T0 + np.arange(0.0, 3.0, 0.05):
        pubs['odom'].publish(transform_to_odometry(world.base_transform(), 0.0, 0.0, 'odom', 'base_link', t))
    pubs['camera_info'].publish(camera_to_camera_info(world.camera, T0 + 1.0))
    graph.settle(0.3)
    frame = world.config.camera.frame
    pubs['image_raw'].publish(pixels_to_image(world.render_image().gray, 'mono8', frame, T0 + 1.0))
    assert graph.spin_until(lambda: len(graph.got['microphone_table']) >= 1, 30.0), proc.log()
    # an image without markers: both microphones are still held, seen 0.5 s before it
    blank = np.zeros_like(world.render_image().gray)
    pubs['image_raw'].publish(pixels_to_image(blank, 'mono8', frame, T0 + 1.5))
    assert graph.spin_until(lambda: len(graph.got['microphone_table']) >= 2, 30.0), proc.log()
    first, second = graph.got['microphone_table'][:2]
    assert [f.name for f in first.fields] == ['x', 'y', 'z', 'channel', 'cov_xx', 'cov_xy', 'cov_xz',
                                              'cov_yy', 'cov_yz', 'cov_zz', 'age']
    assert {f.name: f.datatype for f in first.fields}['channel'] == PointField.INT32
    assert first.header.frame_id == 'odom'
    assert time_to_ns(first.header.stamp) == time_to_ns(seconds_to_time(T0 + 1.0))
    assert time_to_ns(second.header.stamp) == time_to_ns(seconds_to_time(T0 + 1.5))
    truth = {m.channel: np.asarray(m.position, float) for m in world.scenario.wireless}
    rows = {r.channel: r for r in microphone_table_rows(first)}
    assert set(rows) == set(truth) == {2, 3}
    for channel, row in rows.items():
        assert np.linalg.norm(row.position - truth[channel]) < 0.1, (channel, row.position)
        assert row.age == 0.0
        w = np.linalg.eigvalsh(row.covariance)
        assert w[0] > 0 and w[-1] < 0.01 ** 2 * 100
        # the full covariance, not an isotropic sigma: unequal axes
        assert w[-1] > 1.5 * w[0], w
    later = {r.channel: r for r in microphone_table_rows(second)}
    assert set(later) == {2, 3}
    for channel, row in later.items():
        assert row.age == pytest.approx(0.5, abs=1e-3)
        np.testing.assert_allclose(row.position, rows[channel].position, atol=1e-6)
        assert np.trace(row.covariance) > np.trace(rows[channel].covariance)   # process noise since
