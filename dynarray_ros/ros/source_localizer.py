# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node: audio packets + microphone positions -> evidence grid -> most likely sound source.

Subscribes ``audio`` (sensor_msgs/PointCloud2, reliable), ``odom`` (nav_msgs/Odometry, world<-base),
``microphones`` (`ros.codecs.microphones`) and ``microphones_progress``; publishes ``source``
(geometry_msgs/PointStamped), ``sources`` (MarkerArray), ``evidence_grid`` (PointCloud2 x, y, z,
intensity) and ``/diagnostics``; offers ``~/reset`` (std_srvs/Trigger).

Everything works from message stamps: robot microphone positions come from the odometry interpolated at
the packet stamp, wireless ones from the latest ``microphones`` sighting at or before it, within
``mic_timeout`` (`acoustics.wireless_microphones`). The subscription callback only decodes and queues; the
worker thread runs the core `SourceLocalizer`, so a slow computation shows up as queue latency (and, past
``queue_size``, counted drops) in the diagnostics. A packet waits until odometry covers its stamp (at
most ``odom_wait`` wall time) and, while a mic_localizer publishes ``microphones_progress``, until the
images up to its stamp are done (`acoustics.image_progress`, ``mic_wait``), so replays at any speed use
the same inputs.
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy: one BLAS thread
import math
import re
import sys
import threading
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from dynarray_ros.acoustics.evidence_autosave import EvidenceAutosave
from dynarray_ros.acoustics.geometry_monitor import FAILED, GeometryMonitor
from dynarray_ros.acoustics.image_progress import ImageProgress
from dynarray_ros.acoustics.packet_queue import PacketQueue, QueuedPacket
from dynarray_ros.acoustics.source_localization import SETTINGS_CLASSES, SourceLocalizer
from dynarray_ros.acoustics.wireless_microphones import BAD, WirelessMicrophoneStore
from dynarray_ros.audio.packet_intake import PacketIntake
from dynarray_ros.audio.stream_health import AudioStreamMonitor
from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.core.diagnostics import ERROR
from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.core.microphone import robot_and_wireless
from dynarray_ros.core.spatial_grid import GridTooLargeError
from dynarray_ros.ros.codecs.audio import pointcloud2_to_audio
from dynarray_ros.ros.codecs.evidence_grid import evidence_cloud, evidence_points, INTENSITY_MODES
from dynarray_ros.ros.codecs.microphones import decode_microphone_marker, microphone_markers
from dynarray_ros.ros.codecs.odometry import odometry_to_transform
from dynarray_ros.ros.codecs.progress import promises_microphones
from dynarray_ros.ros.codecs.sources import point_stamped, sources_marker_array
from dynarray_ros.ros.codecs.stamps import time_to_ns, time_to_seconds
from dynarray_ros.ros.node_base import declare_parameters, declare_settings, NodeBase
from dynarray_ros.ros.node_parameters import SOURCE_LOCALIZER
from dynarray_ros.ros.node_runner import run_node

#: sightings kept per wireless microphone for the packets still queued: 34 s of stamps at 30 images/s (at
#: least the odometry buffer's 30 s), 341 s at 3/s; 64 (21 s at 3/s) is less than a lagging node falls
#: behind (measured in bench/soak.py on a loaded machine)
WIRELESS_HISTORY = 1024


class SourceLocalizerNode(NodeBase):
    """rclpy wrapper of `SourceLocalizer` (see the module docstring)."""

    def __init__(self, node_name='source_localizer', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_parameters(self, SOURCE_LOCALIZER)
        gp = self.get_parameter
        mode = gp('evidence_intensity').value
        if mode not in INTENSITY_MODES:
            raise ValueError(f'parameter evidence_intensity: {mode!r} is not one of '
                             f'{", ".join(INTENSITY_MODES)}')
        self.add_on_set_parameters_callback(self._check_parameters)
        path = gp('array_file').value or str(default_array_file())
        try:
            self.config = load_array_config(path)
            settings = {name: declare_settings(self, cls, self.config).value
                        for name, cls in SETTINGS_CLASSES.items()}
            self.localizer = SourceLocalizer.from_config(self.config, **settings)
        except (ArrayConfigError, GridTooLargeError) as exc:
            what = 'array file' if isinstance(exc, ArrayConfigError) else 'grid'
            self.get_logger().fatal(f'{what} refused: {exc}')
            raise
        self.world_frame = self.config.world_frame
        self.robot = [(m.name, m.channel, m.position) for m in self.config.microphones if m.mount == 'robot']
        self.names = self.config.names
        self.channel_of = {m.name: m.channel for m in self.config.microphones}
        self.poses = PoseBuffer(tolerance_s=gp('odom_tolerance').value)
        self.wireless = WirelessMicrophoneStore(WIRELESS_HISTORY, self.channel_of, self.world_frame)
        self.intake = PacketIntake(AudioStreamMonitor(self.config.sample_rate, self.config.packet_samples,
                                                      rate_window_s=float(gp('rate_window').value)),
                                   self.diag, self._warn)
        self.geometry = GeometryMonitor(self.config.grid, self.localizer.min_separation)
        self.progress = ImageProgress()
        self._state_lock = threading.Lock()  # guards the localizer against reset during processing
        self.autosave = EvidenceAutosave(gp('persist_path').value, self.localizer.evidence, self.diag,
                                         self._log, self._state_lock)
        self.autosave.restore()
        self._queue = PacketQueue(self._cv, self.progress)
        self._last_evidence_stamp = -math.inf
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=int(gp('audio_qos_depth').value))
        self.create_subscription(PointCloud2, 'audio', self._on_audio, qos)
        self.create_subscription(Odometry, 'odom', self._on_odom, 500)  # deep: bursts of fast replays
        self.create_subscription(MarkerArray, 'microphones', self._on_microphones, 50)
        self.create_subscription(Header, 'microphones_progress', self._on_mic_progress, 50)
        self.pub_source = self.create_publisher(PointStamped, 'source', 10)
        self.pub_sources = self.create_publisher(MarkerArray, 'sources', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub_evidence = self.create_publisher(PointCloud2, 'evidence_grid', latched)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._progress_topic = self.resolve_topic_name('microphones_progress')
        self.start_diagnostics(gp('diagnostics_period').value)
        self.start_worker(self._work, 'source_localizer_worker')
        self.get_logger().info(
            f'array {path}: {len(self.names)} microphones ({", ".join(self.names)}), grid '
            f'{self.config.grid.shape} cells of {self.config.grid.resolution} m in {self.world_frame}')

    def _check_parameters(self, params):
        for prm in params:
            if prm.name == 'evidence_intensity' and prm.value not in INTENSITY_MODES:
                return SetParametersResult(successful=False, reason=f'evidence_intensity must be one of '
                                           f'{", ".join(INTENSITY_MODES)}, got {prm.value!r}')
        return SetParametersResult(successful=True)

    def _log(self, level, text):
        """Log ``text`` at ``level``: 'info', 'warning', 'error' (a failing disk: every 30 s) or FAILED."""
        # one call site per severity: rclpy refuses a call site whose severity changes
        if level == FAILED:  # the geometry analysis failed: repeats with every packet of those positions
            self.get_logger().warning(text, throttle_duration_sec=5.0)
        elif level == 'error':
            self.get_logger().error(text, throttle_duration_sec=30.0)
        elif level == 'warning':
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def _param(self, name):
        return self.get_parameter(name).value

    # ----------------------------------------------------------------- inputs (executor thread)
    def _on_odom(self, msg):
        try:
            stamp_ns, transform = odometry_to_transform(msg)
        except (ValueError, TypeError) as exc:
            self._warn('bad odometry', f'odometry refused: {exc}')
            return
        if msg.header.frame_id and msg.header.frame_id != self.world_frame:
            self._warn('odometry in wrong frame', f'odometry frame {msg.header.frame_id!r} is not the world '
                       f'frame {self.world_frame!r}; used as if it were')
        stamp = stamp_ns * 1e-9
        with self._cv:
            outcome = self.poses.add(stamp, transform)
            rejection = self.poses.last_rejection
            if outcome != 'jump':
                self._queue.covered_by_odometry(stamp)
        if outcome == 'jump':
            self._warn('odometry jumps', f'odometry refused: {rejection} at stamp {stamp:.6f} s')
            return
        if outcome == 'relocalized':
            self._warn('odometry relocalizations', f'odometry re-localised: the jump persisted '
                       f'({rejection}); accepted, no pose is interpolated across it')
        self.diag.count('odometry messages')

    def _on_microphones(self, msg):
        stamps = set()
        for m in microphone_markers(msg):
            stamps.add(time_to_ns(m.header.stamp))
            self._take_marker(m)
        with self._cv:
            self._warn_missed(self.progress.on_microphones(stamps, time.monotonic(), self._param('mic_wait')))
            self._cv.notify_all()

    def _take_marker(self, m):
        """Record one ``microphones`` marker in the store (or warn why it is ignored)."""
        try:
            d = decode_microphone_marker(m)
        except ValueError:  # a non-finite sphere: the store says so after its other checks
            d = None
        key, problem = self.wireless.take(BAD if d is None else d.kind, m.text, int(m.id),
                                          time_to_seconds(m.header.stamp), m.header.frame_id,
                                          *(() if d is None else (d.position, d.sigma)))
        if problem:
            self._warn(key, problem)
        elif key:
            self.diag.count(key)

    def _on_mic_progress(self, msg):
        with self._cv:
            missed = self.progress.on_progress(time_to_seconds(msg.stamp), time_to_ns(msg.stamp),
                                               promises_microphones(msg), time.monotonic(),
                                               self._param('mic_wait'))
            self._warn_missed(missed)
            self._cv.notify_all()

    def _warn_missed(self, notes):
        for n in notes:
            self._warn('promised microphones missing', f'microphones_progress at {n.stamp:.6f} s promised '
                       f'microphones that did not arrive within mic_wait ({self._param("mic_wait")} s); '
                       'going on without them')

    def _on_audio(self, msg):
        arrival = time.monotonic()
        self.diag.tick('audio packets', arrival)
        self.diag.count('audio packets received')
        stamp = time_to_seconds(msg.header.stamp)
        try:
            packet = pointcloud2_to_audio(msg, expected_names=self.names)
        except ValueError as exc:  # AudioPacketError is a ValueError
            self.intake.refused(stamp, msg.width, str(exc))
            return
        usable = self.intake.accept(stamp, packet)
        if usable is None:
            return
        with self._cv:
            if self._queue.put(QueuedPacket(stamp, *usable, arrival, msg.header.stamp),
                               int(self._param('queue_size'))):
                self._warn('queue drops', 'processing cannot keep up: oldest queued packet dropped')

    def _on_reset(self, request, response):
        with self._state_lock:
            self.localizer.reset()
        self._last_evidence_stamp = -math.inf
        self.diag.count('resets')
        response.success, response.message = True, 'evidence grid cleared'
        self.get_logger().info('evidence grid cleared on request')
        return response

    # ----------------------------------------------------------------- worker thread
    def _work(self):
        while self.running:
            with self._cv:
                packet, ahead = self._queue.next(
                    self.is_running, float(self._param('odom_wait')), bool(self.robot),
                    self._images_reported, float(self._param('mic_wait')), self._warn_missed)
            if packet is None:
                return
            if ahead:
                self.diag.count('packets ahead of the image stream')
            try:
                self._process(packet)
                self.autosave.save_when_due(float(self._param('persist_period')))
            except Exception as exc:  # noqa: BLE001 - a bug must not kill the worker; say it loudly
                self.diag.count('processing errors')
                self.diag.report(ERROR, 'processing error', time.monotonic())
                self.get_logger().error(f'packet processing failed: {type(exc).__name__}: {exc}',
                                        throttle_duration_sec=5.0)

    def _images_reported(self):
        return self.count_publishers(self._progress_topic) > 0

    def _process(self, packet):
        stamp, names, header_stamp = packet.stamp, packet.names, packet.header_stamp
        start = time.monotonic()
        self.diag.latency('queue wait', start - packet.arrival)
        with self._cv:
            pose = self.poses.at(stamp)
        if pose is None and self.robot:
            self.diag.count('packets without odometry')
        known = robot_and_wireless(self.robot, pose, float(self._param('robot_mic_sigma')),
                                   self.wireless.at(stamp, float(self._param('mic_timeout'))).values())
        log = self.geometry.update(names, known, self.diag)
        if log is not None:
            self._log(*log)
        with self._state_lock:
            result = self.localizer.process_packet(packet.frames, names, stamp, known)
            clusters = list(result.clusters) if result.used else []
            evidence = None
            if result.used and stamp - self._last_evidence_stamp >= float(self._param('evidence_period')):
                evidence, self._last_evidence_stamp = self.localizer.evidence.log_odds.copy(), stamp
        done = time.monotonic()
        self.diag.latency('processing', done - start)
        self.diag.tick('processed packets', done)
        if not result.used:
            self.diag.count('packets not used')
            # one counter per kind of reason (the details, e.g. which microphones, vary per packet)
            self.diag.count('not used: ' + re.split(r'[(:;]', result.reason, maxsplit=1)[0].strip())
            self.diag.set_value('last reason not used', result.reason)
            return
        self.diag.count('packets used')
        self.diag.set_value('microphones in use', ', '.join(result.mic_ids))
        if clusters and clusters[0].log_likelihood >= float(self._param('min_log_likelihood')):
            best = clusters[0]
            self.pub_source.publish(point_stamped(best.centroid, self.world_frame, header_stamp))
            self.diag.count('sources published')
            self.diag.set_value('best source', '[%.2f, %.2f, %.2f] L_c=%.1f' % (*best.centroid,
                                                                                best.log_likelihood))
        n_max = int(self._param('max_sources'))
        self.pub_sources.publish(sources_marker_array(clusters[:n_max], self.world_frame, header_stamp))
        if evidence is not None:
            points, values = evidence_points(evidence, self.config.grid,
                                             float(self._param('evidence_threshold')),
                                             self._param('evidence_intensity'))
            self.pub_evidence.publish(evidence_cloud(points, values, self.world_frame, header_stamp))
        self.diag.latency('packet to source (wall)', time.monotonic() - packet.arrival)

    def update_diagnostics(self, now):
        """Sample the queue, the wireless microphones, the evidence and the image-progress publishers."""
        with self._cv:
            self.diag.set_value('queue length', len(self._queue))
        self.diag.set_value('wireless microphones seen', ', '.join(self.wireless.names()) or 'none')
        self.diag.set_value('evidence updates', int(self.localizer.evidence.n_updates))
        # whether packets are held for the image stream: this node's own view of the graph, which may
        # lag another node's after a start-up
        self.diag.set_value('image progress publishers', self.count_publishers(self._progress_topic))

    def destroy_node(self):
        """Stop the worker thread, save the evidence grid, then destroy the node."""
        self.stop_worker()
        self.autosave.save(final=True)
        return super().destroy_node()


def main(args=None):
    """Run the node (``ros2 run dynarray_ros source_localizer``; ROS arguments in ``args``/argv)."""
    return run_node('source_localizer', SourceLocalizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
