# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A simulated robot in a room, for tests and demos.

Plays a scenario (``scenario_file``, see `simulation_scenario`) on a simulated timeline and publishes what
the robot's sensors would: ``audio`` (PointCloud2 packets, continuous, stamped with the first sample's
time), ``image_raw`` + ``camera_info`` (the robot camera's view of the wireless microphones' fiducials),
``odom`` (world<-base), ``ground_truth/source`` (PointStamped) and ``ground_truth/microphones``
(MarkerArray); optionally ``/clock``. The robot drives the scenario's tour and obeys ``cmd_vel`` (Twist)
while commands keep coming. ``~/tour_done`` (std_msgs/Bool, latched) turns true when the tour is over.

Stamps: simulated time t maps to ``start_time + t``; the clock runs ``rate_factor`` times faster than the
wall clock (if rendering cannot keep up, the simulated clock slows down instead of skipping: stamps stay
consistent and the achieved rate is reported in /diagnostics).
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy: one BLAS thread
import math
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Bool
from visualization_msgs.msg import MarkerArray

from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.core.diagnostics import Diagnostics
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array
from dynarray_ros.ros.codecs.microphones import microphones_marker_array
from dynarray_ros.ros.codecs.sources import point_stamped
from dynarray_ros.ros.codecs.stamps import seconds_to_time
from dynarray_ros.ros.node_runner import describe as _desc
from dynarray_ros.simulation.real_time_pacer import RealTimePacer
from dynarray_ros.simulation.sensor_playback import (AudioPacket, CameraFrame, OdometrySample,
                                                     SensorPlayback)
from dynarray_ros.simulation.sensor_schedule import SensorSchedule
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario, ScenarioError,
                                                         SimulatedWorld)

# ground_truth/microphones spheres: 1 cm across (3 sigma), as exact as a marker can show
TRUTH_SIGMA_M = 0.01 / 3.0


def odometry_msg(stamp, world_frame, base_frame, transform, linear, angular):
    """Build a nav_msgs/Odometry of ``transform`` (world<-base) and body-frame velocity (m/s, rad/s)."""
    msg = Odometry()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = world_frame
    msg.child_frame_id = base_frame
    p, q = transform.translation, transform.quaternion
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = (float(v) for v in p)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    cov = np.zeros(36)
    cov[[0, 7, 14, 21, 28, 35]] = [1e-6, 1e-6, 1e-9, 1e-9, 1e-9, 1e-6]
    msg.pose.covariance = cov.tolist()
    msg.twist.twist.linear.x = float(linear)
    msg.twist.twist.angular.z = float(angular)
    return msg


def image_msg(stamp, frame_id, pixels, encoding):
    """Build a sensor_msgs/Image from (h, w) uint8 (mono8, bayer_*8) or (h, w, 3) uint8 BGR pixels."""
    img = np.ascontiguousarray(pixels, dtype=np.uint8)
    if encoding == 'rgb8':
        img = np.ascontiguousarray(img[:, :, ::-1])
    msg = Image()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(img.shape[0]), int(img.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(img.strides[0])
    msg.data = img.tobytes()
    return msg


def camera_info_msg(stamp, camera):
    """Build a sensor_msgs/CameraInfo of a `CameraModel`."""
    d = camera.to_camera_info_dict()
    msg = CameraInfo()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = d['frame_id']
    msg.width, msg.height = int(d['width']), int(d['height'])
    msg.distortion_model = d['distortion_model']
    msg.d = [float(v) for v in d['d']]
    msg.k = [float(v) for v in d['k']]
    msg.r = [float(v) for v in d['r']]
    msg.p = [float(v) for v in d['p']]
    return msg


class SimulatorNode(Node):
    """rclpy wrapper of `SimulatedWorld` with a paced simulation thread (see the module docstring)."""

    def __init__(self, node_name='simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p('array_file', '', _desc('Array description YAML; empty: the installed config/array.yaml.',
                                  read_only=True))
        p('scenario_file', '', _desc('Scenario YAML; empty: the installed config/scenario_default.yaml.',
                                     read_only=True))
        p('rate_factor', 1.0, _desc('Simulated seconds per wall second (1: real time, 5: five times '
                                    'faster).', 0.01, 100.0, read_only=True))
        p('publish_clock', False, _desc('Publish the simulated time on /clock (for use_sim_time).',
                                        read_only=True))
        p('start_time', -1.0, _desc('Stamp of simulated t = 0 (s since the epoch); negative: the wall '
                                    'clock when the simulation starts.', -1.0, 2.0 ** 31, read_only=True))
        p('run_tour', True, _desc('Drive the scenario\'s tour (cmd_vel still overrides it).', read_only=True))
        p('stop_after_tour', False, _desc('Exit once the tour is over and end_delay has passed.'))
        p('end_delay', 1.0, _desc('Simulated time after the tour before tour_done is followed by exit (s).',
                                  0.0, 3600.0))
        p('wait_for_subscribers', 10.0, _desc('Wall time to wait for subscribers on audio, image_raw, '
                                              'camera_info and odom before the clock starts (s); 0: start '
                                              'at once.', 0.0, 600.0, read_only=True))
        p('min_subscribers', 1, ParameterDescriptor(
            description='Subscribers of each of audio, image_raw, camera_info and odom that '
                        'wait_for_subscribers waits for.',
            read_only=True, integer_range=[IntegerRange(from_value=0, to_value=100, step=1)]))
        p('odom_rate', 30.0, _desc('Odometry messages per simulated second (Hz).', 1.0, 1000.0,
                                   read_only=True))
        p('image_rate', 0.0, _desc('Camera images per simulated second (Hz); 0: the scenario\'s rate.',
                                   0.0, 100.0, read_only=True))
        p('ground_truth_rate', 1.0, _desc('ground_truth/* messages per simulated second (Hz).', 0.01, 100.0,
                                          read_only=True))
        p('cmd_vel_timeout', 0.5, _desc('A cmd_vel command holds for this long (simulated s).', 0.01, 10.0))
        p('max_duration', 0.0, _desc('Stop after this much simulated time (s); 0: no limit.', 0.0, 1e7,
                                     read_only=True))

        gp = self.get_parameter
        self.config = load_array_config(gp('array_file').value or str(default_array_file()))
        scenario_path = gp('scenario_file').value or default_scenario_file()
        self.scenario = load_scenario(scenario_path, self.config)
        self.world = SimulatedWorld(self.scenario, self.config, run_tour=bool(gp('run_tour').value))
        self.encoding = self.scenario.camera.encoding
        self.world_lock = threading.Lock()
        self.diag = Diagnostics(f'dynarray_ros: {self.get_name()}',
                                hardware_id=self.get_fully_qualified_name())

        self.pub_audio = self.create_publisher(PointCloud2, 'audio', QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.pub_image = self.create_publisher(Image, 'image_raw', 10)
        self.pub_info = self.create_publisher(CameraInfo, 'camera_info', 10)
        self.pub_odom = self.create_publisher(Odometry, 'odom', 50)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub_truth = self.create_publisher(PointStamped, 'ground_truth/source', latched)
        self.pub_truth_mics = self.create_publisher(MarkerArray, 'ground_truth/microphones', latched)
        self.pub_done = self.create_publisher(Bool, '~/tour_done', latched)
        self.pub_clock = (self.create_publisher(ClockMsg, '/clock', 10) if gp('publish_clock').value
                          else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Twist, 'cmd_vel', self._on_cmd_vel, 10)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self.finished = False
        self.achieved_rate = math.nan
        self._stop = threading.Event()
        self.pub_done.publish(Bool(data=False))
        self._thread = threading.Thread(target=self._run, name='simulator', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f'scenario {scenario_path}: source at {self.scenario.source.position.tolist()}, '
            f'{len(self.scenario.wireless)} wireless microphones, {len(self.scenario.tour)} tour stops, '
            f'rate factor {gp("rate_factor").value}')

    # ----------------------------------------------------------------- inputs
    def _on_cmd_vel(self, msg):
        v, w = msg.linear.x, msg.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self.diag.count('bad cmd_vel')
            self.get_logger().warning('cmd_vel with non-finite values ignored', throttle_duration_sec=5.0)
            return
        with self.world_lock:
            self.world.command_velocity(v, w, float(self.get_parameter('cmd_vel_timeout').value))
        self.diag.count('cmd_vel messages')

    # ----------------------------------------------------------------- simulation thread
    def _wait_for_subscribers(self):
        limit = float(self.get_parameter('wait_for_subscribers').value)
        deadline = time.monotonic() + limit
        while limit > 0 and time.monotonic() < deadline and not self._stop.is_set():
            n = int(self.get_parameter('min_subscribers').value)
            pubs = (self.pub_audio, self.pub_image, self.pub_info, self.pub_odom)
            if all(pub.get_subscription_count() >= n for pub in pubs):
                time.sleep(1.0)  # let the other endpoints of those processes match too
                return
            time.sleep(0.05)

    def _run(self):
        try:
            self._simulate()
        except Exception as exc:  # noqa: BLE001 - report, then let main() exit non-zero
            if not self._stop.is_set() and self.context.ok():  # else: shut down under our feet
                self.get_logger().fatal(f'simulation failed: {type(exc).__name__}: {exc}')
                self.failed = exc
        self.finished = True

    def _simulate(self):
        self.failed = None
        self._wait_for_subscribers()
        gp = self.get_parameter
        start = float(gp('start_time').value)
        t0 = time.time() if start < 0 else start
        cfg = self.config
        image_rate = float(gp('image_rate').value) or self.scenario.camera.rate_hz
        schedule = SensorSchedule(cfg.packet_samples / cfg.sample_rate, 1.0 / float(gp('odom_rate').value),
                                  1.0 / image_rate, 1.0 / float(gp('ground_truth_rate').value))
        playback = SensorPlayback(self.world, schedule, cfg.packet_samples, self.encoding,
                                  bool(gp('run_tour').value), end_delay_s=float(gp('end_delay').value),
                                  max_duration_s=float(gp('max_duration').value), lock=self.world_lock)
        pacer = RealTimePacer(float(gp('rate_factor').value))
        while not self._stop.is_set():
            step = playback.step()
            out = [m for output in step.outputs for m in self._messages(output, t0)]
            pacer.wait_for(step.t)
            if self.pub_clock is not None:
                self.pub_clock.publish(ClockMsg(clock=seconds_to_time(t0 + step.t)))
            for pub, msg in out:
                pub.publish(msg)
            pacer.done(step.t)
            self.achieved_rate = pacer.achieved_rate
            if step.tour_completed:
                self.pub_done.publish(Bool(data=True))
                self.get_logger().info(f'tour done at simulated t = {step.t:.2f} s')
            if playback.finished(step.t, bool(gp('stop_after_tour').value)):
                return

    def _messages(self, output, t0):
        """``(publisher, message)`` pairs of one playback output, stamped ``t0 +`` its simulated time."""
        cfg = self.config
        if isinstance(output, OdometrySample):
            return [(self.pub_odom, odometry_msg(t0 + output.t, cfg.world_frame, cfg.base_frame, output.pose,
                                                 output.linear, output.angular))]
        if isinstance(output, AudioPacket):
            self.diag.count('audio packets')
            return [(self.pub_audio, audio_to_pointcloud2(output.frames, self.world.channel_names,
                                                          t0 + output.start_s, cfg.base_frame))]
        if isinstance(output, CameraFrame):
            self.diag.count('images')
            self.diag.set_value('markers in view', ', '.join(str(i) for i in output.visible_ids) or 'none')
            stamp = t0 + output.t
            return [(self.pub_info, camera_info_msg(stamp, self.world.camera)),
                    (self.pub_image, image_msg(stamp, cfg.camera.frame, output.pixels, self.encoding))]
        stamp = t0 + output.t
        located = [(w.name, w.channel, w.position, TRUTH_SIGMA_M, stamp) for w in output.wireless]
        return [(self.pub_truth, point_stamped(output.source, cfg.world_frame, stamp)),
                (self.pub_truth_mics, microphones_marker_array(located, cfg.world_frame))]

    def _publish_diagnostics(self):
        now = time.monotonic()
        with self.world_lock:
            self.diag.set_value('simulated time (s)', float(self.world.t))
            self.diag.set_value('tour stop', f'{self.world.tour.index}/{len(self.world.tour.stops)} '
                                f'({self.world.tour.phase})')
        self.diag.set_value('achieved rate factor', float(self.achieved_rate))
        self.pub_diag.publish(diagnostic_array([self.diag.status(now)], self.get_clock().now().to_msg()))

    def destroy_node(self):
        """Stop the simulation thread, then destroy the node."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        return super().destroy_node()


def main(args=None):
    """Run the simulator (``ros2 run dynarray_ros simulator``; ROS arguments in ``args``/argv)."""
    rclpy.init(args=args)
    try:
        node = SimulatorNode()
    except (ArrayConfigError, ScenarioError, ValueError, ParameterException) as exc:
        print(f'simulator: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    rc = 0
    try:
        while rclpy.ok() and not node.finished:
            rclpy.spin_once(node, timeout_sec=0.1)
        if getattr(node, 'failed', None) is not None:
            rc = 1
        else:
            # let the last messages leave before the process goes
            end = time.monotonic() + 0.5
            while rclpy.ok() and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == '__main__':
    sys.exit(main())
