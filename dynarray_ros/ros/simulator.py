# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A simulated robot in a room, for tests and demos.

Plays a scenario (``scenario_file``, see `simulation_scenario`) on a simulated timeline and publishes what
the robot's sensors would: ``audio`` (PointCloud2 packets, continuous, stamped with the first sample's
time), ``image_raw`` + ``camera_info`` (the robot camera's view of the wireless microphones' fiducials),
``odom`` (world<-base), ``ground_truth/source`` (PointStamped) and ``ground_truth/microphones``
(MarkerArray); optionally ``/clock``. The robot drives the scenario's tour and obeys ``cmd_vel``
(TwistStamped, or Twist with ``cmd_vel_stamped`` false: `ros.codecs.twist`) while commands keep coming.
``~/tour_done`` (std_msgs/Bool, latched) turns true when the tour is over.

Team scenarios (a ``team`` section: one room, source and set of wireless microphones, a start pose and tour
per robot): ``robot_index`` picks the robot this process plays, started in that robot's namespace
(``-r __ns:=/robot2``: its topics become ``/robot2/audio``, ...); one process per robot, so a team's
rendering spreads over the cores. Each robot's camera sees whichever wireless microphones its tour passes.

Stamps: simulated time t maps to ``start_time + clock_offset + t``; the clock runs ``rate_factor`` times
faster than the wall clock (if rendering cannot keep up, the simulated clock slows down instead of skipping:
stamps stay consistent and the achieved rate is reported in /diagnostics).
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy: one BLAS thread
import math
import sys
import threading
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Bool

from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.ros.codecs.stamps import seconds_to_time
from dynarray_ros.ros.codecs.twist import cmd_vel_type, velocity_of
from dynarray_ros.ros.node_base import (ARRAY_FILE, CMD_VEL_STAMPED, declare_parameters, NodeBase,
                                        ParameterSpec)
from dynarray_ros.ros.simulated_sensors import (AUDIO, CAMERA_INFO, IMAGE, MESSAGE_TYPES, ODOMETRY,
                                                SensorMessages, TRUE_MICROPHONES, TRUE_SOURCE)
from dynarray_ros.simulation.real_time_pacer import RealTimePacer
from dynarray_ros.simulation.sensor_playback import AudioPacket, CameraFrame, SensorPlayback
from dynarray_ros.simulation.sensor_schedule import SensorSchedule
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario, ScenarioError,
                                                         SimulatedWorld)

# wall s between /diagnostics messages
DIAGNOSTICS_PERIOD_S = 1.0
# wall s between checks for subscribers, and the wait once they are there so the other endpoints of
# those processes match too
SUBSCRIBER_POLL_S = 0.05
MATCH_SETTLE_S = 1.0
# wall s the last messages get to leave before the process exits
FLUSH_S = 0.5


# name, default, description, optional range, read-only: README's simulator parameter table
PARAMETERS = (
    ARRAY_FILE,
    ParameterSpec('scenario_file', '', 'Scenario YAML; empty: the installed config/scenario_default.yaml.',
                  read_only=True),
    ParameterSpec('rate_factor', 1.0, 'Simulated seconds per wall second (1: real time, 5: five times '
                  'faster).', 0.01, 100.0, read_only=True),
    ParameterSpec('publish_clock', False, 'Publish the simulated time on /clock (for use_sim_time).',
                  read_only=True),
    ParameterSpec('start_time', -1.0, 'Stamp of simulated t = 0 (s since the epoch); negative: the wall '
                  'clock when the simulation starts.', -1.0, 2.0 ** 31, read_only=True),
    ParameterSpec('robot_index', 0, 'Which robot of the scenario\'s team to play (0-based; 0 without a '
                  'team section).', 0, 1000, read_only=True),
    ParameterSpec('clock_offset', 0.0, 'Added to every stamp (s): this robot\'s clock error against the '
                  'team\'s.', -3600.0, 3600.0, read_only=True),
    ParameterSpec('run_tour', True, 'Drive the scenario\'s tour (cmd_vel still overrides it).',
                  read_only=True),
    ParameterSpec('stop_after_tour', False, 'Exit once the tour is over and end_delay has passed.'),
    ParameterSpec('end_delay', 1.0, 'Simulated time after the tour before tour_done is followed by exit (s).',
                  0.0, 3600.0),
    ParameterSpec('wait_for_subscribers', 10.0, 'Wall time to wait for subscribers on audio, image_raw, '
                  'camera_info and odom before the clock starts (s); 0: start at once.', 0.0, 600.0,
                  read_only=True),
    ParameterSpec('min_subscribers', 1, 'Subscribers of each of audio, image_raw, camera_info and odom that '
                  'wait_for_subscribers waits for.', 0, 100, read_only=True),
    ParameterSpec('odom_rate', 30.0, 'Odometry messages per simulated second (Hz).', 1.0, 1000.0,
                  read_only=True),
    ParameterSpec('image_rate', 0.0, 'Camera images per simulated second (Hz); 0: the scenario\'s rate.',
                  0.0, 100.0, read_only=True),
    ParameterSpec('ground_truth_rate', 1.0, 'ground_truth/* messages per simulated second (Hz).', 0.01, 100.0,
                  read_only=True),
    CMD_VEL_STAMPED,
    ParameterSpec('cmd_vel_timeout', 0.5, 'A cmd_vel command holds for this long (simulated s).', 0.01, 10.0),
    ParameterSpec('max_duration', 0.0, 'Stop after this much simulated time (s); 0: no limit.', 0.0, 1e7,
                  read_only=True),
)


class SimulatorNode(NodeBase):
    """rclpy wrapper of `SimulatedWorld` with a paced simulation thread (see the module docstring)."""

    def __init__(self, node_name='simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_parameters(self, PARAMETERS)
        gp = self.get_parameter
        self.config = load_array_config(gp('array_file').value or str(default_array_file()))
        scenario_path = gp('scenario_file').value or default_scenario_file()
        index = int(gp('robot_index').value)
        self.scenario = load_scenario(scenario_path, self.config).for_robot(index)
        self.world = SimulatedWorld(self.scenario, self.config, run_tour=bool(gp('run_tour').value),
                                    robot_index=index)
        self.encoding = self.scenario.camera.encoding
        self.world_lock = threading.Lock()

        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        qos = {AUDIO: QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE), IMAGE: 10,
               CAMERA_INFO: 10, ODOMETRY: 50, TRUE_SOURCE: latched, TRUE_MICROPHONES: latched}
        self.pubs = {topic: self.create_publisher(MESSAGE_TYPES[topic], topic, qos[topic]) for topic in qos}
        self.pub_done = self.create_publisher(Bool, '~/tour_done', latched)
        self.pub_clock = (self.create_publisher(ClockMsg, '/clock', 10) if gp('publish_clock').value
                          else None)
        self.create_subscription(cmd_vel_type(bool(gp(CMD_VEL_STAMPED.name).value)), 'cmd_vel',
                                 self._on_cmd_vel, 10)
        self.start_diagnostics(DIAGNOSTICS_PERIOD_S)
        self.finished = False
        self.failed = None
        self.achieved_rate = math.nan
        self.pub_done.publish(Bool(data=False))
        self.start_worker(self._run, 'simulator')
        self.get_logger().info(
            f'scenario {scenario_path}: source at {self.scenario.source.position.tolist()}, '
            f'{len(self.scenario.wireless)} wireless microphones, {len(self.scenario.tour)} tour stops, '
            f'rate factor {gp("rate_factor").value}')

    # ----------------------------------------------------------------- inputs
    def _on_cmd_vel(self, msg):
        v, w = velocity_of(msg)
        if not (math.isfinite(v) and math.isfinite(w)):
            self._warn('bad cmd_vel', 'cmd_vel with non-finite values ignored')
            return
        with self.world_lock:
            self.world.command_velocity(v, w, float(self.get_parameter('cmd_vel_timeout').value))
        self.diag.count('cmd_vel messages')

    # ----------------------------------------------------------------- simulation thread
    def _wait_for_subscribers(self):
        limit = float(self.get_parameter('wait_for_subscribers').value)
        deadline = time.monotonic() + limit
        while limit > 0 and time.monotonic() < deadline and self.running:
            n = int(self.get_parameter('min_subscribers').value)
            pubs = [self.pubs[topic] for topic in (AUDIO, IMAGE, CAMERA_INFO, ODOMETRY)]
            if all(pub.get_subscription_count() >= n for pub in pubs):
                time.sleep(MATCH_SETTLE_S)
                return
            time.sleep(SUBSCRIBER_POLL_S)

    def _run(self):
        try:
            self._simulate()
        except Exception as exc:  # noqa: BLE001 - report, then let main() exit non-zero
            if self.running and self.context.ok():  # else: shut down under our feet
                self.get_logger().fatal(f'simulation failed: {type(exc).__name__}: {exc}')
                self.failed = exc
        self.finished = True

    def _simulate(self):
        self._wait_for_subscribers()
        gp = self.get_parameter
        start = float(gp('start_time').value)
        t0 = (time.time() if start < 0 else start) + float(gp('clock_offset').value)
        cfg = self.config
        image_rate = float(gp('image_rate').value) or self.scenario.camera.rate_hz
        schedule = SensorSchedule(cfg.packet_samples / cfg.sample_rate, 1.0 / float(gp('odom_rate').value),
                                  1.0 / image_rate, 1.0 / float(gp('ground_truth_rate').value))
        playback = SensorPlayback(self.world, schedule, cfg.packet_samples, self.encoding,
                                  bool(gp('run_tour').value), end_delay_s=float(gp('end_delay').value),
                                  max_duration_s=float(gp('max_duration').value), lock=self.world_lock)
        messages = SensorMessages(cfg, self.world.camera, self.world.channel_names, self.encoding, t0)
        pacer = RealTimePacer(float(gp('rate_factor').value))
        while self.running:
            step = playback.step()
            out = []
            for output in step.outputs:
                self._account(output)
                out += messages.of(output)
            pacer.wait_for(step.t)
            if self.pub_clock is not None:
                self.pub_clock.publish(ClockMsg(clock=seconds_to_time(t0 + step.t)))
            for topic, msg in out:
                self.pubs[topic].publish(msg)
            pacer.done(step.t)
            self.achieved_rate = pacer.achieved_rate
            if step.tour_completed:
                self.pub_done.publish(Bool(data=True))
                self.get_logger().info(f'tour done at simulated t = {step.t:.2f} s')
            if playback.finished(step.t, bool(gp('stop_after_tour').value)):
                return

    def _account(self, output):
        if isinstance(output, AudioPacket):
            self.diag.count('audio packets')
        elif isinstance(output, CameraFrame):
            self.diag.count('images')
            self.diag.set_value('markers in view', ', '.join(str(i) for i in output.visible_ids) or 'none')

    def update_diagnostics(self, now):
        """Sample the simulated time, the tour's progress and the achieved rate (before each status)."""
        with self.world_lock:
            self.diag.set_value('simulated time (s)', float(self.world.t))
            self.diag.set_value('tour stop', f'{self.world.tour.index}/{len(self.world.tour.stops)} '
                                f'({self.world.tour.phase})')
        self.diag.set_value('achieved rate factor', float(self.achieved_rate))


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
            end = time.monotonic() + FLUSH_S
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
