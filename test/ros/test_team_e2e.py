# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Three installed fusion nodes (/robot1..3, separate processes) localize one source as a team over DDS.

The packets and poses of team scene 0 (``evaluation.team_trials``: 3 robots with their own 2 microphones
in their own thirds of a reverberant room) are published to each node's ``audio`` and ``odom``; robot 2's
clock runs 1 s ahead (its audio and odometry stamps), robot 3 is killed after half of its tour. The core
alone gives 0.075 / 1.564 / 0.016 m per robot and 0.014 m for the team on this scene.
"""

from pathlib import Path
import time

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from dynarray_ros.evaluation import team_trials  # noqa: E402
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402

pytestmark = [pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[2]
ROBOTS = ('robot1', 'robot2', 'robot3')
CLOCK_OFFSET_S = {'robot1': 0.0, 'robot2': 1.0, 'robot3': 0.0}
KILLED, KILLED_AFTER = 'robot3', 2          # killed after its first 2 of 4 locations


def _array_file(tmp_path):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text(encoding='utf-8'))
    doc['frames']['world'] = 'map'
    path = tmp_path / 'array.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


class _Robot:
    """The test's side of one robot: its audio and odometry publishers, its estimates."""

    def __init__(self, node, name, scene, recording):
        self.name, self.scene, self.recording = name, scene, recording
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=200)
        self.audio = node.create_publisher(PointCloud2, f'/{name}/audio', qos)
        self.odom = node.create_publisher(Odometry, f'/{name}/odom', 100)
        self.source, self.alone, self.n_source = None, None, 0
        # the rendered scene is not at full scale: one gain per robot (GCC-PHAT ignores it) keeps it unclipped
        self.gain = 0.5 / max(float(np.abs(p).max()) for _, _, p in recording)
        node.create_subscription(PointStamped, f'/{name}/source', self._on_source, 100)
        node.create_subscription(PointStamped, f'/{name}/source_alone', self._on_alone, 100)

    def _on_source(self, msg):
        self.source = np.array([msg.point.x, msg.point.y, msg.point.z])
        self.n_source += 1

    def _on_alone(self, msg):
        self.alone = np.array([msg.point.x, msg.point.y, msg.point.z])

    def play(self, k):
        """Publish location ``k``: the poses at every packet stamp, then the packets (robot channels)."""
        _, stamps, packets = self.recording[k]
        offset = CLOCK_OFFSET_S[self.name]
        pose = self.scene.robot_pose(k)
        duration = self.scene.packet_samples / self.scene.sample_rate
        for t in list(stamps) + [stamps[-1] + duration]:
            self.odom.publish(transform_to_odometry(pose, 0.0, 0.0, 'map', 'base_link', float(t + offset)))
        names = list(self.scene.robot_microphones)
        for t, frames in zip(stamps, packets):
            samples = frames[:len(names)] * self.gain
            self.audio.publish(audio_to_pointcloud2(samples, names, float(t + offset), 'base_link'))


def test_three_nodes_localize_together_with_a_clock_offset_and_a_killed_robot(ros_process, ros_node,
                                                                              tmp_path):
    per_robot, recordings = team_trials.record_team(0)
    truth = per_robot[0].source_position
    path = _array_file(tmp_path)
    procs = {r: ros_process('source_localizer', {'array_file': str(path), 'robot_id': r, 'queue_size': 1000,
                                                 'team_snapshot_period': 1.0},
                            args=['--ros-args', '-r', f'__ns:=/{r}']) for r in ROBOTS}
    node, spin_until = ros_node('team_driver')
    robots = {r: _Robot(node, r, per_robot[i], recordings[i]) for i, r in enumerate(ROBOTS)}
    assert spin_until(lambda: all(rb.audio.get_subscription_count() >= 1 for rb in robots.values()), 60.0)
    for k in range(per_robot[0].n_locations):
        for r, rb in robots.items():
            if r == KILLED and k >= KILLED_AFTER:
                continue
            rb.play(k)
            spin_until(lambda: False, 0.2)
        if k == KILLED_AFTER - 1:
            # let robot 3 process what it has and share it, then kill it mid-run
            done = spin_until(lambda: robots[KILLED].n_source >= 10 * KILLED_AFTER, 120.0)
            assert done, procs[KILLED].log()
            spin_until(lambda: False, 2.0)
            procs[KILLED].proc.kill()
    survivors = [r for r in ROBOTS if r != KILLED]
    # every packet gives a source but the first of a stream (no pose before it yet): 39 of 40
    n_packets = 10 * per_robot[0].n_locations - 1
    assert spin_until(lambda: all(robots[r].n_source >= n_packets for r in survivors), 240.0), \
        {r: robots[r].n_source for r in survivors}
    spin_until(lambda: False, 3.0)        # the last increments arrive
    errors = {r: float(np.linalg.norm(robots[r].source - truth)) for r in survivors}
    alone = {r: float(np.linalg.norm(robots[r].alone - truth)) for r in survivors}
    print('team errors', errors, 'alone', alone)
    assert max(errors.values()) <= 0.25, (errors, alone)
    # robot 2 alone is lost (1.56 m in the core); with the team it is not, its clock 1 s ahead or not
    assert alone['robot2'] > 0.5 > errors['robot2']
    assert np.linalg.norm(robots['robot1'].source - robots['robot2'].source) <= 0.1
    time.sleep(0.1)
