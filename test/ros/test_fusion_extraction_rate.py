# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The installed fusion node extracts sources by wall time, not after every packet, with default parameters.

A burst of packets (far faster than real time) with their odometry and a ``microphone_table``: every
packet is used, ``source`` comes at most once per ``extraction.period`` (counted from the arrival times,
so a slow machine only lengthens the run) and the last packet's evidence is still published (the
trailing extraction). Extraction after every packet would publish one ``source`` per packet.
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from dynarray_ros.acoustics.source_extraction import ExtractionSettings  # noqa: E402
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.microphone_table import microphone_table, MicrophoneRow  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns  # noqa: E402

pytestmark = [pytest.mark.ros]

SL = 'source_localizer'
T0 = 6_000_000.0   # s: an old recording's stamps
PACKETS = 120      # the burst: 22 s of audio
RENDERED = 6       # packets rendered, cycled (the rate is the point, not the scene)
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: sources beyond span / period: the first extraction, and one whose start and arrival are apart
SLACK = 2


def test_a_burst_of_packets_is_used_in_full_and_sources_come_by_time(ros_process, ros_node, world):
    period = ExtractionSettings().period
    assert period > 0.0
    proc = ros_process(SL, {'diagnostics_period': 0.2})
    node, spin_until = ros_node('extraction_rate_driver')
    diag, sources = {}, []

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith(SL):
                diag.update(diagnostic_values(s))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)

    def on_source(msg):
        sources.append((time_to_ns(msg.header.stamp), time.monotonic()))
    node.create_subscription(PointStamped, 'source', on_source, RELIABLE)
    pubs = {t: node.create_publisher(c, t, RELIABLE) for t, c in
            (('audio', PointCloud2), ('odom', Odometry), ('microphone_table', PointCloud2))}
    assert spin_until(lambda: diag and all(p.get_subscription_count() for p in pubs.values()), 40.0), \
        proc.log()
    cfg = world.config
    T = cfg.packet_samples / cfg.sample_rate
    frames = [world.render_audio(k * T, cfg.packet_samples) for k in range(RENDERED)]
    for t in T0 + np.arange(-0.5, PACKETS * T + 1.0, 0.1):
        pubs['odom'].publish(transform_to_odometry(world.base_transform(), 0.0, 0.0, 'odom', 'base_link', t))
    rows = [MicrophoneRow(m.channel, np.asarray(m.position, float), np.eye(3) * 1e-4, 0.0)
            for m in world.scenario.wireless]
    pubs['microphone_table'].publish(microphone_table(rows, 'odom', T0 - 0.1))
    spin_until(lambda: False, 0.5)
    last = 0
    for k in range(PACKETS):
        stamp = T0 + k * T
        pubs['audio'].publish(audio_to_pointcloud2(frames[k % RENDERED], world.channel_names, stamp,
                                                   cfg.base_frame))
        last = time_to_ns(seconds_to_time(stamp))

    def count(key):
        return int(float(diag.get(key, 0)))
    assert spin_until(lambda: count('packets used') == PACKETS and last in {s for s, _ in sources}, 120.0), \
        (diag, proc.log())
    spin_until(lambda: False, 2 * period + 0.5)   # nothing more comes once the last evidence is out
    arrivals = [t for _, t in sources]
    span = arrivals[-1] - arrivals[0]
    assert count('packets not used') == 0 and count('queue drops') == 0, diag
    assert len(sources) <= span / period + SLACK, (len(sources), span, diag)
    assert count('extractions') == len(sources), diag
    assert sorted(s for s, _ in sources) == [s for s, _ in sources]   # newest evidence, in order
