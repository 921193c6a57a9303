# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What the demo follows over topics while its nodes run: estimates, truth, microphones, path, evidence.

:class:`DemoMonitor` subscribes to ``source``, ``ground_truth/source``, ``microphones``, ``odom``,
``evidence_grid`` and ``/diagnostics`` and keeps the latest of each (the robot path thinned to points
`PATH_STEP_M` apart), for the demo's progress lines and its final report and picture; with a
``namespace`` (a team robot's), those of that namespace (``/diagnostics`` stays global).
"""

import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from dynarray_ros.evaluation.evidence_picture import evidence_from_cells
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values
from dynarray_ros.ros.codecs.evidence_grid import cloud_fields
from dynarray_ros.ros.codecs.microphones import marker_array_to_microphones
from dynarray_ros.ros.codecs.odometry import odometry_to_transform
from dynarray_ros.ros.codecs.sources import point_stamped_to_position
from dynarray_ros.ros.codecs.stamps import ConversionError

# the robot path keeps a pose only when it is this far (m) from the last one kept: enough for a picture
PATH_STEP_M = 0.02


class DemoMonitor(Node):
    """Listens to a demo run (see the module docstring); the latest values are attributes."""

    def __init__(self, node_name='dynarray_demo', namespace=None):
        super().__init__(node_name, namespace=namespace)
        self.source = None
        self.n_source = 0
        self.truth = None
        self.wireless = {}
        self.path = []
        self.evidence = None
        self.diag = {}
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(PointStamped, 'source', self._on_source, 10)
        self.create_subscription(PointStamped, 'ground_truth/source', self._on_truth, latched)
        self.create_subscription(MarkerArray, 'microphones', self._on_microphones, 10)
        self.create_subscription(Odometry, 'odom', self._on_odom, 50)
        self.create_subscription(PointCloud2, 'evidence_grid', self._on_evidence, latched)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)

    def _on_source(self, msg):
        try:
            _, self.source = point_stamped_to_position(msg)
        except ConversionError:
            return  # a malformed estimate is neither shown nor counted
        self.n_source += 1

    def _on_truth(self, msg):
        try:
            _, self.truth = point_stamped_to_position(msg)
        except ConversionError:
            return

    def _on_microphones(self, msg):
        try:
            located, _ = marker_array_to_microphones(msg)
        except ConversionError:
            return  # a malformed message has nothing to show
        for name, _, position, _, _ in located:
            self.wireless[name] = position

    def _on_odom(self, msg):
        try:
            _, pose = odometry_to_transform(msg)
        except ConversionError:
            return
        x, y = (float(v) for v in pose.translation[:2])
        if not self.path or np.hypot(x - self.path[-1][0], y - self.path[-1][1]) > PATH_STEP_M:
            self.path.append((x, y, 0.0))

    def _on_evidence(self, msg):
        self.evidence = msg

    def _on_diagnostics(self, msg):
        for st in msg.status:
            self.diag[st.name.split(': ')[-1]] = diagnostic_values(st)

    def spin_until_quiet(self, quiet_s):
        """Spin until no ``source`` estimate has arrived for ``quiet_s`` wall seconds."""
        quiet = time.monotonic()
        while time.monotonic() - quiet < quiet_s:
            before = self.n_source
            rclpy.spin_once(self, timeout_sec=0.1)
            if self.n_source != before:
                quiet = time.monotonic()

    def progress_line(self, elapsed_s):
        """One line on the run so far: estimates, the latest one and its error, microphones located."""
        err = '' if self.truth is None else ', error %.3f m' % np.linalg.norm(self.source - self.truth)
        return ('%5.1f s: %d estimates, latest [%.2f, %.2f, %.2f]%s; microphones located: %s'
                % (elapsed_s, self.n_source, *self.source, err, ', '.join(sorted(self.wireless)) or 'none'))

    def summary_lines(self, rate_factor):
        """Lines on the simulator's achieved rate and the fusion's packet counts, from /diagnostics."""
        lines = []
        sim, fusion = self.diag.get('simulator', {}), self.diag.get('source_localizer', {})
        if sim:
            lines.append('simulator: achieved rate factor %s (asked %.1f)'
                         % (sim.get('achieved rate factor', '?'), rate_factor))
        if fusion:
            lines.append('source_localizer: %s packets received, %s used, processing median %s s'
                         % (fusion.get('audio packets received', '?'), fusion.get('packets used', '?'),
                            fusion.get('processing latency median (s)', '?')))
        return lines

    def evidence_log_odds(self, grid):
        """Return the latest ``evidence_grid`` as values (n_cells,) of ``grid``, or None before one came."""
        if self.evidence is None:
            return None
        cloud = cloud_fields(self.evidence, ('x', 'y', 'z', 'intensity'))
        return evidence_from_cells(grid, cloud[:, :3], cloud[:, 3])
