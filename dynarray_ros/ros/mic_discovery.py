# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Microphone discovery: the robot turns in place until it has seen every wireless microphone.

Subscribes ``microphones`` (visualization_msgs/MarkerArray from ``mic_localizer``: ns "microphones",
id = channel, text = name) and ``odom`` (nav_msgs/Odometry, its yaw is integrated); publishes
``cmd_vel`` (geometry_msgs/Twist, angular.z only) while searching. The core
``discovery.DiscoveryController`` decides: it stops when every fiducial microphone of the array file has
been seen, or when a full turn (plus ``grace`` s for detections still in flight) found no more, or after
``timeout`` s. Then the node sends zero Twists, logs what was found and publishes it as a JSON
std_msgs/String on ``discovery/result`` (latched): ``{"found": [...], "missing": [...], "unexpected":
[...], "turned_rad": ..., "duration_s": ..., "reason": ..., "first_seen": {...}, "complete": bool}``.
/diagnostics shows the state, the found and missing microphones and the rotation so far.
"""

import json
import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from dynarray_ros.core.array_config import default_array_file, load_array_config
from dynarray_ros.core.diagnostics import Diagnostics, ERROR, WARN
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array
from dynarray_ros.ros.codecs.microphones import marker_array_to_microphones
from dynarray_ros.ros.codecs.odometry import odometry_to_transform
from dynarray_ros.ros.node_runner import describe as _desc, run_node
from dynarray_ros.vision.discovery import DiscoveryController


def yaw_of(transform):
    """Yaw (rad) about world +z of a world<-base ``Transform``."""
    R = transform.rotation
    return math.atan2(R[1, 0], R[0, 0])


class MicDiscoveryNode(Node):
    """rclpy wrapper of `DiscoveryController` (see the module docstring)."""

    def __init__(self, node_name='mic_discovery', **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p('array_file', '', _desc('Array description YAML; empty: the installed config/array.yaml.',
                                  read_only=True))
        p('angular_speed', 0.5, _desc('Turn rate while searching (rad/s; negative turns clockwise).',
                                      -3.0, 3.0, read_only=True))
        p('full_turn', 2.0 * math.pi, _desc('Rotation after which the search gives up (rad).', 0.1, 20.0,
                                            read_only=True))
        p('grace', 1.5, _desc('After the full turn, wait this long for detections still in flight (s).',
                              0.0, 30.0, read_only=True))
        p('timeout', 120.0, _desc('Give up after this long whatever the rotation (s).', 1.0, 3600.0,
                                  read_only=True))
        p('start_delay', 1.0, _desc('Wait this long after the first odometry before turning (s).', 0.0,
                                    60.0, read_only=True))
        p('control_rate', 10.0, _desc('cmd_vel messages per second while searching (Hz).', 1.0, 100.0,
                                      read_only=True))
        p('odom_timeout', 10.0, _desc('Fail when no odometry arrives for this long (s).', 0.5, 600.0))

        gp = self.get_parameter
        path = gp('array_file').value or str(default_array_file())
        self.config = load_array_config(path)
        wireless = [m for m in self.config.microphones if m.mount == 'fiducial']
        self.names_by_channel = {int(m.channel): m.name for m in wireless}
        self.controller = DiscoveryController([m.name for m in wireless],
                                              angular_speed=float(gp('angular_speed').value),
                                              full_turn=float(gp('full_turn').value),
                                              grace_s=float(gp('grace').value),
                                              timeout_s=float(gp('timeout').value))
        self.diag = Diagnostics(f'dynarray_ros: {self.get_name()}',
                                hardware_id=self.get_fully_qualified_name())
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._t0 = time.monotonic()
        self._yaw = None
        self._odom_wall = None
        self._first_odom_wall = None
        self._stop_sent = 0
        self.result = None
        self.failed = None

        self.pub_cmd = self.create_publisher(Twist, 'cmd_vel', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub_result = self.create_publisher(String, 'discovery/result', latched)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(MarkerArray, 'microphones', self._on_microphones, 10)
        self.create_subscription(Odometry, 'odom', self._on_odom, 20)
        self.create_timer(1.0 / float(gp('control_rate').value), self._control, clock=self._wall)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self.get_logger().info(f'array {path}: looking for {", ".join(self.controller.expected)} '
                               f'(turning at {self.controller.angular_speed:g} rad/s, at most '
                               f'{self.controller.full_turn:.2f} rad)')

    # ----------------------------------------------------------------- inputs
    def _on_odom(self, msg):
        try:
            _, transform = odometry_to_transform(msg)
        except ValueError as exc:
            self.diag.count('bad odometry')
            self.get_logger().warning(f'odometry refused: {exc}', throttle_duration_sec=5.0)
            return
        self._yaw = yaw_of(transform)
        self._odom_wall = time.monotonic()
        if self._first_odom_wall is None:
            self._first_odom_wall = self._odom_wall
        self.diag.count('odometry messages')

    def _on_microphones(self, msg):
        try:
            located, _ = marker_array_to_microphones(msg)
        except ValueError as exc:
            self.diag.count('bad microphone markers')
            self.get_logger().warning(f'microphones message refused: {exc}', throttle_duration_sec=5.0)
            return
        names = []
        for name, channel, _, _, _ in located:
            names.append(name or self.names_by_channel.get(channel, f'channel {channel}'))
        before = set(self.controller.found)
        self.controller.saw(names, time.monotonic() - self._t0)
        for n in self.controller.found:
            if n not in before:
                self.get_logger().info(f'found {n} after turning {self.controller.turned:.2f} rad; still '
                                       f'missing: {", ".join(self.controller.missing) or "none"}')
        self.diag.count('microphone messages')

    # ----------------------------------------------------------------- control loop
    def _control(self):
        now = time.monotonic()
        if self.result is not None:
            if self._stop_sent < 5:  # a few zero commands so the robot surely stops
                self.pub_cmd.publish(Twist())
                self._stop_sent += 1
            return
        odom_timeout = float(self.get_parameter('odom_timeout').value)
        if self._yaw is None:
            if now - self._t0 > odom_timeout:
                self._finish(f'no odometry within {odom_timeout:g} s', failed=True)
            else:
                self.get_logger().warning('waiting for odometry before turning', throttle_duration_sec=5.0)
            return
        if now - self._odom_wall > odom_timeout:
            self._finish(f'odometry stopped for more than {odom_timeout:g} s', failed=True)
            return
        if now - self._first_odom_wall < float(self.get_parameter('start_delay').value):
            return
        w = self.controller.update(now - self._t0, self._yaw)
        if self.controller.done:
            self._finish(self.controller.reason)
            return
        cmd = Twist()
        cmd.angular.z = float(w)
        self.pub_cmd.publish(cmd)
        self.diag.count('cmd_vel messages')

    def _finish(self, reason, failed=False):
        self.pub_cmd.publish(Twist())
        report = self.controller.report().to_dict()
        if failed:
            report['reason'] = reason
            self.failed = reason
        self.result = report
        self.pub_result.publish(String(data=json.dumps(report, sort_keys=True)))
        log = self.get_logger().warning if (report['missing'] or failed) else self.get_logger().info
        log(f'discovery finished ({report["reason"]}): found {", ".join(report["found"]) or "none"}; '
            f'missing {", ".join(report["missing"]) or "none"}; turned {report["turned_rad"]:.2f} rad in '
            f'{report["duration_s"]:.1f} s')
        self._publish_diagnostics()

    def _publish_diagnostics(self):
        now = time.monotonic()
        c = self.controller
        if self.result is not None:
            state = 'done'
        else:
            state = 'waiting for odometry' if self._yaw is None else 'searching'
        self.diag.set_value('state', state)
        self.diag.set_value('found', ', '.join(c.found) or 'none')
        self.diag.set_value('missing', ', '.join(c.missing) or 'none')
        self.diag.set_value('turned (rad)', float(c.turned))
        if self.result is not None:
            self.diag.set_value('reason', self.result['reason'])
            self.diag.clear()
            if self.failed:
                self.diag.report(ERROR, f'discovery failed: {self.failed}', now)
            elif self.result['missing']:
                self.diag.report(WARN, 'not every wireless microphone was found', now)
        self.pub_diag.publish(diagnostic_array([self.diag.status(now)], self.get_clock().now().to_msg()))


def _stop_robot(node):
    node.pub_cmd.publish(Twist())  # never leave the robot turning


def main(args=None):
    """Run the node (``ros2 run dynarray_ros mic_discovery``; ROS arguments in ``args``/argv)."""
    return run_node('mic_discovery', MicDiscoveryNode, args, on_exit=_stop_robot)


if __name__ == '__main__':
    sys.exit(main())
