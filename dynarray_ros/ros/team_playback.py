# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A recorded robot team played to fusion nodes in namespaces: each robot's audio and odometry, its estimates.

`RobotPlayback` publishes one robot's rendered packets (``evaluation.team_trials.record_team``) on
``/<robot>/audio`` (robot microphones only, one gain per robot so nothing clips: GCC-PHAT ignores it) and
its pose at every packet stamp on ``/<robot>/odom`` (frame ``map``), stamps shifted by the robot's clock
offset, and keeps the last ``/<robot>/source`` (team), ``/<robot>/source_alone`` and
``/<robot>/evidence_grid`` it receives. Used by
``demo --robots N`` and the team tests.
"""

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from dynarray_ros.evaluation.evidence_picture import evidence_from_cells
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
from dynarray_ros.ros.codecs.evidence_grid import cloud_fields
from dynarray_ros.ros.codecs.odometry import transform_to_odometry

#: the largest sample value after the gain (full scale 1)
PEAK = 0.5
#: depth of the reliable audio publisher: a whole location's packets and more
AUDIO_DEPTH = 200


class RobotPlayback:
    """One robot's recording (``scene``, ``recording``: ``scenes.record_scene`` output) to its namespace."""

    def __init__(self, node, name, scene, recording, clock_offset_s=0.0, frame='map'):
        self.name, self.scene, self.recording = name, scene, recording
        self.offset = float(clock_offset_s)
        self.frame = frame
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=AUDIO_DEPTH)
        self.audio = node.create_publisher(PointCloud2, f'/{name}/audio', qos)
        self.odom = node.create_publisher(Odometry, f'/{name}/odom', 100)
        self.source, self.alone, self.n_source = None, None, 0
        node.create_subscription(PointStamped, f'/{name}/source', self._on_source, 100)
        node.create_subscription(PointStamped, f'/{name}/source_alone', self._on_alone, 100)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.evidence = None
        node.create_subscription(PointCloud2, f'/{name}/evidence_grid', self._on_evidence, latched)
        self.gain = PEAK / max(float(np.abs(p).max()) for _, _, p in recording)

    def _on_source(self, msg):
        self.source = np.array([msg.point.x, msg.point.y, msg.point.z])
        self.n_source += 1

    def _on_alone(self, msg):
        self.alone = np.array([msg.point.x, msg.point.y, msg.point.z])

    def _on_evidence(self, msg):
        self.evidence = msg

    def evidence_values(self, grid):
        """Return the latest ``evidence_grid`` as values (n_cells,) of ``grid`` (None before one came)."""
        if self.evidence is None:
            return None
        cloud = cloud_fields(self.evidence, ('x', 'y', 'z', 'intensity'))
        return evidence_from_cells(grid, cloud[:, :3], cloud[:, 3])

    def connected(self) -> bool:
        """Whether a fusion node listens to this robot's audio."""
        return self.audio.get_subscription_count() >= 1

    def play(self, k):
        """Publish location ``k``: the poses at every packet stamp (and the end), then the packets."""
        _, stamps, packets = self.recording[k]
        pose = self.scene.robot_pose(k)
        duration = self.scene.packet_samples / self.scene.sample_rate
        for t in list(stamps) + [stamps[-1] + duration]:
            self.odom.publish(transform_to_odometry(pose, 0.0, 0.0, self.frame, 'base_link',
                                                    float(t + self.offset)))
        names = list(self.scene.robot_microphones)
        for t, frames in zip(stamps, packets):
            self.audio.publish(audio_to_pointcloud2(frames[:len(names)] * self.gain, names,
                                                    float(t + self.offset), 'base_link'))

    def errors(self, truth):
        """Return how far (m) the last team and alone estimates are from ``truth`` (3,); inf: none yet."""
        def err(p):
            return float(np.linalg.norm(p - truth)) if p is not None else float('inf')
        return err(self.source), err(self.alone)
