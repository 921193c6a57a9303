# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Microphone discovery: the robot turns in place until it has seen every wireless microphone.

Subscribes ``microphones`` (visualization_msgs/MarkerArray from ``mic_localizer``: ns "microphones",
id = channel, text = name) and ``odom`` (the robot pose, `ros.pose_input`: its yaw is integrated);
publishes ``cmd_vel`` (geometry_msgs/TwistStamped in the base frame, or Twist with ``cmd_vel_stamped``
false: `ros.codecs.twist`; angular.z only) while searching. The core
``discovery.DiscoveryController`` decides, guarded by ``discovery_search.DiscoverySearch`` (odometry
timeouts, start delay): it stops when every fiducial microphone of the array file has been seen, or when
a full turn (plus ``grace`` s for detections still in flight) found no more, or after ``timeout`` s. Then
the node sends zero commands, logs what was found and publishes it as a JSON std_msgs/String on
``discovery/result`` (latched): ``{"found": [...], "missing": [...], "unexpected": [...], "turned_rad":
..., "duration_s": ..., "reason": ..., "first_seen": {...}, "complete": bool}``. /diagnostics shows the
state, the found and missing microphones and the rotation so far.
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy and cv2: one thread each
import json
import math
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from dynarray_ros.core.array_config import default_array_file, load_array_config
from dynarray_ros.core.diagnostics import ERROR, WARN
from dynarray_ros.ros.codecs.microphones import marker_array_to_microphones
from dynarray_ros.ros.codecs.twist import cmd_vel_type, velocity_command
from dynarray_ros.ros.node_base import (ARRAY_FILE, CMD_VEL_STAMPED, declare_parameters, NodeBase,
                                        ParameterSpec)
from dynarray_ros.ros.node_runner import run_node
from dynarray_ros.ros.pose_input import POSE_TYPE, PoseSubscription
from dynarray_ros.vision.discovery import DiscoveryController
from dynarray_ros.vision.discovery_search import DiscoverySearch

# zero commands sent once the search is over, so the robot surely stops even if one is lost
STOP_COMMANDS = 5
# wall s between /diagnostics messages
DIAGNOSTICS_PERIOD_S = 1.0
# wall s between two "waiting for odometry" log lines
WAITING_LOG_PERIOD_S = 5.0

PARAMETERS = (
    ARRAY_FILE,
    POSE_TYPE,
    CMD_VEL_STAMPED,
    ParameterSpec('angular_speed', 0.5, 'Turn rate while searching (rad/s; negative turns clockwise).',
                  -3.0, 3.0, read_only=True),
    ParameterSpec('full_turn', 2.0 * math.pi, 'Rotation after which the search gives up (rad).', 0.1, 20.0,
                  read_only=True),
    ParameterSpec('grace', 1.5, 'After the full turn, wait this long for detections still in flight (s).',
                  0.0, 30.0, read_only=True),
    ParameterSpec('timeout', 120.0, 'Give up after this long whatever the rotation (s).', 1.0, 3600.0,
                  read_only=True),
    ParameterSpec('start_delay', 1.0, 'Wait this long after the first odometry before turning (s).', 0.0,
                  60.0, read_only=True),
    ParameterSpec('control_rate', 10.0, 'cmd_vel messages per second while searching (Hz).', 1.0, 100.0,
                  read_only=True),
    ParameterSpec('odom_timeout', 10.0, 'Fail when no odometry arrives for this long (s).', 0.5, 600.0),
)


def yaw_of(transform):
    """Yaw (rad) about world +z of a world<-base ``Transform``."""
    R = transform.rotation
    return math.atan2(R[1, 0], R[0, 0])


class MicDiscoveryNode(NodeBase):
    """rclpy wrapper of `DiscoverySearch` (see the module docstring)."""

    def __init__(self, node_name='mic_discovery', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_parameters(self, PARAMETERS)
        gp = self.get_parameter
        path = gp('array_file').value or str(default_array_file())
        self.config = load_array_config(path)
        wireless = [m for m in self.config.microphones if m.mount == 'fiducial']
        self.controller = DiscoveryController([m.name for m in wireless],
                                              angular_speed=float(gp('angular_speed').value),
                                              full_turn=float(gp('full_turn').value),
                                              grace_s=float(gp('grace').value),
                                              timeout_s=float(gp('timeout').value))
        self.search = DiscoverySearch(self.controller, {int(m.channel): m.name for m in wireless},
                                      time.monotonic())
        self._stop_sent = 0

        self.stamped = bool(gp(CMD_VEL_STAMPED.name).value)
        self.pub_cmd = self.create_publisher(cmd_vel_type(self.stamped), 'cmd_vel', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub_result = self.create_publisher(String, 'discovery/result', latched)
        self.create_subscription(MarkerArray, 'microphones', self._on_microphones, 10)
        PoseSubscription(self, self._on_pose, self._warn, 20)
        self.create_timer(1.0 / float(gp('control_rate').value), self._control,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.start_diagnostics(DIAGNOSTICS_PERIOD_S)
        self.get_logger().info(f'array {path}: looking for {", ".join(self.controller.expected)} '
                               f'(turning at {self.controller.angular_speed:g} rad/s, at most '
                               f'{self.controller.full_turn:.2f} rad)')

    @property
    def result(self):
        """The discovery report (dict) once the search is over, else None."""
        return self.search.result

    @property
    def failed(self):
        """The reason of a failed search (no or stopped odometry), else None."""
        return self.search.failure

    # ----------------------------------------------------------------- inputs
    def _on_pose(self, stamp_ns, frame_id, transform):  # only the yaw is used: any world frame will do
        self.search.odometry(yaw_of(transform), time.monotonic())
        self.diag.count('odometry messages')

    def _on_microphones(self, msg):
        try:
            located, _ = marker_array_to_microphones(msg)
        except ValueError as exc:
            self._warn('bad microphone markers', f'microphones message refused: {exc}')
            return
        for n in self.search.sighting([(name, channel) for name, channel, *_ in located], time.monotonic()):
            self.get_logger().info(f'found {n} after turning {self.controller.turned:.2f} rad; still '
                                   f'missing: {", ".join(self.controller.missing) or "none"}')
        self.diag.count('microphone messages')

    # ----------------------------------------------------------------- control loop
    def _control(self):
        if self.result is not None:
            if self._stop_sent < STOP_COMMANDS:
                self.turn(0.0)
                self._stop_sent += 1
            return
        gp = self.get_parameter
        step = self.search.step(time.monotonic(), float(gp('odom_timeout').value),
                                float(gp('start_delay').value))
        if step.finished:
            self._finish()
        elif step.angular is not None:
            self.turn(step.angular)
            self.diag.count('cmd_vel messages')
        elif self.search.yaw is None:
            self.get_logger().warning('waiting for odometry before turning',
                                      throttle_duration_sec=WAITING_LOG_PERIOD_S)

    def turn(self, angular: float):
        """Publish one ``cmd_vel``: turn in place at ``angular`` rad/s (0: stop), stamped now if stamped."""
        self.pub_cmd.publish(velocity_command(0.0, angular, self.stamped, self.get_clock().now(),
                                              self.config.base_frame))

    def _finish(self):
        self.turn(0.0)
        report = self.result
        self.pub_result.publish(String(data=json.dumps(report, sort_keys=True)))
        log = self.get_logger().warning if (report['missing'] or self.failed) else self.get_logger().info
        log(f'discovery finished ({report["reason"]}): found {", ".join(report["found"]) or "none"}; '
            f'missing {", ".join(report["missing"]) or "none"}; turned {report["turned_rad"]:.2f} rad in '
            f'{report["duration_s"]:.1f} s')
        self.publish_diagnostics()

    def update_diagnostics(self, now):
        """Set the state, found and missing microphones, rotation; the verdict once done."""
        c = self.controller
        self.diag.set_value('state', self.search.state)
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


def _stop_robot(node):
    node.turn(0.0)  # never leave the robot turning


def main(args=None):
    """Run the node (``ros2 run dynarray_ros mic_discovery``; ROS arguments in ``args``/argv)."""
    return run_node('mic_discovery', MicDiscoveryNode, args, on_exit=_stop_robot)


if __name__ == '__main__':
    sys.exit(main())
