# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Team mode through the installed fusion nodes (separate processes, namespaces /robotN, localhost DDS).

A replaying team-mate (this test's process, robot 'ghost') publishes its evidence increments on the team
topic duplicated, reordered and with stamps 1 s off; each node must apply each once, so every node's
team sum (its /diagnostics ``team: evidence sum``) equals the ghost's published cumulative. Then a node
is killed (SIGKILL), the ghost stops and restarts (a new session), and a node started late gets
everything from the survivors' snapshots: the team grid is the same on every robot throughout.
"""

from pathlib import Path
import time

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from std_msgs.msg import UInt8MultiArray  # noqa: E402

from dynarray_ros.acoustics.team_evidence import ContributionBuilder  # noqa: E402
from dynarray_ros.acoustics.team_packet import GridSignature  # noqa: E402
from dynarray_ros.core.array_config import load_array_config  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.team_evidence import team_message  # noqa: E402

pytestmark = [pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[2]
SL = 'source_localizer'
TOPIC = '/team/evidence'


def _array_file(tmp_path):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text(encoding='utf-8'))
    doc['frames']['world'] = 'map'
    doc['grid'] = {'min': [-1.0, -1.0, 0.0], 'max': [1.0, 1.0, 1.0], 'resolution': 0.1}
    path = tmp_path / 'array.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def _increments(signature, n, seed, stamp_offset=0.0):
    """A ghost robot's ``n`` increments (messages) and its published cumulative (n_cells,)."""
    rng = np.random.default_rng(seed)
    builder = ContributionBuilder('ghost', signature)
    own = np.zeros(signature.n_cells)
    out = []
    for i in range(n):
        own += rng.normal(0.0, 2.0, signature.n_cells)
        out.append(team_message(builder.increment(own, i + stamp_offset, i + 1 + stamp_offset)))
    return out, builder.published.copy()


class _Team:
    """The test's view of the team: odometry to each node, the ghost's publisher, the nodes' diagnostics."""

    def __init__(self, node, spin_until):
        self.node, self.spin_until = node, spin_until
        self.values = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.pub = node.create_publisher(UInt8MultiArray, TOPIC, 100)
        self.odom = {}

    def _on_diag(self, msg):
        for s in msg.status:
            self.values[s.hardware_id] = diagnostic_values(s)

    def fix_frame(self, robot):
        """Send the node one pose in ``map`` (it fixes the world frame; the team member starts)."""
        if robot not in self.odom:
            self.odom[robot] = self.node.create_publisher(Odometry, f'/{robot}/odom', 10)
        msg = Odometry()
        msg.header.frame_id = 'map'
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.pose.pose.orientation.w = 1.0
        self.odom[robot].publish(msg)

    def value(self, robot, key):
        return self.values.get(f'/{robot}/{SL}', {}).get(key)

    def wait_sum(self, robots, expected, timeout=30.0):
        """Wait until every node in ``robots`` reports ``expected`` as its team evidence sum (rel 1e-4)."""
        def done():
            for r in robots:
                self.fix_frame(r)
                v = self.value(r, 'team: evidence sum')
                if v is None or abs(float(v) - expected) > 1e-4 * abs(expected) + 1e-3:
                    return False
            return True
        return self.spin_until(done, timeout)


def _start(ros_process, robot, path):
    params = {'array_file': str(path), 'robot_id': robot, 'diagnostics_period': 0.3,
              'team_snapshot_period': 0.5, 'team_silent_after': 2.0}
    return ros_process(SL, params, args=['--ros-args', '-r', f'__ns:=/{robot}'])


def test_team_grid_stays_consistent_through_faults(ros_process, ros_node, tmp_path):
    path = _array_file(tmp_path)
    signature = GridSignature.of(load_array_config(path).grid, 'map')
    nodes = {r: _start(ros_process, r, path) for r in ('robot1', 'robot2')}
    node, spin_until = ros_node('team_ghost')
    team = _Team(node, spin_until)
    assert spin_until(lambda: team.pub.get_subscription_count() >= 2
                      and all(team.value(r, 'team: sessions') is not None or team.fix_frame(r)
                              for r in nodes), 60.0), nodes['robot1'].log()

    # duplicated, reordered increments, stamps 1 s off: applied once each, in any order
    msgs, cumulative = _increments(signature, 8, 0, stamp_offset=1.0)
    order = [3, 0, 1, 1, 7, 2, 5, 4, 6, 0, 7]
    for i in order:
        team.pub.publish(msgs[i])
    expected = float(cumulative.sum())
    assert team.wait_sum(nodes, expected), (team.values, nodes['robot1'].log())
    for r in nodes:
        assert int(team.value(r, 'team: duplicates')) == 3
        assert int(team.value(r, 'team: out of order')) >= 1

    # a robot killed mid-run: the other keeps the evidence
    nodes['robot2'].proc.kill()
    nodes['robot2'].wait(10.0)
    # the ghost restarts: a new session, its first increments again from seq 0
    again, more = _increments(signature, 3, 1)
    for m in again:
        team.pub.publish(m)
    expected += float(more.sum())
    assert team.wait_sum(['robot1'], expected), team.values
    assert int(team.value('robot1', 'team: sessions')) == 2

    # a robot that joins late (the ghost silent): every session once, from robot1's relayed snapshot
    time.sleep(2.5)
    nodes['robot3'] = _start(ros_process, 'robot3', path)
    assert team.wait_sum(['robot1', 'robot3'], expected, 60.0), (
        expected, {r: {k: v for k, v in team.values.get(f'/{r}/{SL}', {}).items() if k.startswith('team')}
                   for r in ('robot1', 'robot3')})
    assert int(team.value('robot3', 'team: sessions')) == 2
    assert int(team.value('robot3', 'team: snapshots applied')) >= 2
