# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A ``microphone_table`` row naming a robot-mounted channel cannot move that microphone (installed node).

The table carries the wireless rows and, in addition, every robot microphone's channel at a wrong place; the
source_localizer refuses and counts the robot rows (``robot microphone markers``, channel 0 included: a
table names each row by its channel, so channel 0 is not an unset marker's id), takes the wireless ones,
and localizes the source with the robot microphones where the odometry puts them.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from test_time_and_trust_nodes import Driver, EVERY_PACKET, SL, T0  # noqa: E402

from sensor_msgs.msg import PointCloud2  # noqa: E402

from dynarray_ros.ros.codecs.microphone_table import microphone_table, MicrophoneRow  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: m^2: the covariance the table claims for every row
ROW_COV = np.eye(3) * 1e-4
#: m: a place far from every robot microphone (the robot stands near the room's centre)
WRONG_PLACE = np.array([4.0, -3.0, 0.2])
#: m: the standing robot's microphones with both wireless ones place the source this close (as the marker
#: test); the robot microphones at WRONG_PLACE put it metres off
TOLERANCE_M = 0.6


def test_a_table_row_naming_a_robot_channel_is_refused_and_counted(ros_process, ros_node, world):
    proc = ros_process(SL, params={**EVERY_PACKET, 'diagnostics_period': 0.2, 'warning_period': 0.0,
                                   'evidence_period': 0.0})
    node, spin_until = ros_node('table_trust_driver')
    d = Driver(node, spin_until, world)
    pub_table = node.create_publisher(PointCloud2, 'microphone_table', 10)
    d.wait_ready()
    assert spin_until(lambda: pub_table.get_subscription_count() > 0, 20.0)
    stamps = [T0 + k * d.T for k in range(8)]
    d.odom(T0 - 0.5, stamps[-1] + 0.5)          # odometry only: the table is the one source of wireless
    robot = [m for m in d.cfg.microphones if m.mount == 'robot']
    rows = [MicrophoneRow(w.channel, np.asarray(w.position, float), ROW_COV, 0.0)
            for w in world.scenario.wireless]
    rows += [MicrophoneRow(m.channel, WRONG_PLACE, ROW_COV, 0.0) for m in robot]
    pub_table.publish(microphone_table(rows, d.cfg.world_frame, T0 - 0.05))
    assert any(m.channel == 0 for m in robot)     # the default array: channel 0 is a robot microphone
    assert spin_until(lambda: d.status.count(SL, 'robot microphone markers') == len(robot)
                      and d.status.count(SL, 'microphone tables') == 1, 10.0), d.status.values.get(SL)
    assert d.status.count(SL, 'unnamed microphone markers') == 0
    assert d.status.count(SL, 'microphone observations') == len(world.scenario.wireless)
    sent = [d.packet(t, k) for k, t in enumerate(stamps)]
    assert d.used(sent), (d.status.values.get(SL), proc.log()[-3000:])
    truth = np.asarray(world.scenario.source.position, dtype=float)
    errors = [np.linalg.norm(d.sources[ns] - truth) for ns in sent[-3:]]
    assert max(errors) < TOLERANCE_M, (errors, proc.log()[-3000:])
    assert 'robot-mounted microphone' in proc.log() and proc.running()
