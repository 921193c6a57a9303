# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node: audio packets + microphone positions -> evidence grid -> most likely sound source.

Subscribes ``audio`` (sensor_msgs/PointCloud2, reliable), ``odom`` (world<-base, `ros.pose_input`: its
frame is the world frame), ``microphone_table`` (full covariances; once one has arrived the ``microphones``
markers are ignored: `acoustics.microphone_table_intake`), ``microphones``, ``microphones_progress``;
publishes ``source``, ``source_pose``, ``sources``, ``source_table``, ``evidence_grid`` (`ros.source_outputs`)
and ``/diagnostics``; offers ``~/reset`` (std_srvs/Trigger: clears the evidence and the source ids).

Everything works from message stamps: robot microphone positions come from the odometry interpolated at
the packet stamp, wireless ones from the latest ``microphones`` sighting at or before it, within
``mic_timeout`` (`acoustics.wireless_microphones`). The subscription callback only decodes and queues; the
worker thread runs the core `SourceLocalizer` through `acoustics.packet_fusion`, so a slow computation
shows up as queue latency (and, past ``queue_size``, counted drops) in the diagnostics. A packet waits
until odometry covers its stamp (at most ``odom_wait`` wall time) and, while a mic_localizer publishes
``microphones_progress``, until the images up to its stamp are done (`acoustics.image_progress`,
``mic_wait``), so replays at any speed use the same inputs.
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy: one BLAS thread
import sys
import time

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from dynarray_ros.acoustics.evidence_autosave import EvidenceAutosave
from dynarray_ros.acoustics.geometry_monitor import FAILED
from dynarray_ros.acoustics.image_progress import ImageProgress
from dynarray_ros.acoustics.microphone_table_intake import MicrophoneTableIntake
from dynarray_ros.acoustics.packet_fusion import PacketFusion
from dynarray_ros.acoustics.packet_queue import PacketQueue, QueuedPacket
from dynarray_ros.acoustics.source_localization import SETTINGS_CLASSES, SourceLocalizer
from dynarray_ros.audio.packet_intake import PacketIntake
from dynarray_ros.audio.stream_health import AudioStreamMonitor
from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.core.odometry_intake import OdometryIntake
from dynarray_ros.core.spatial_grid import GridTooLargeError
from dynarray_ros.core.stall_watch import StallWatch
from dynarray_ros.ros.codecs.audio import pointcloud2_to_audio
from dynarray_ros.ros.codecs.microphone_table import microphone_table_rows
from dynarray_ros.ros.codecs.microphones import read_microphones
from dynarray_ros.ros.codecs.progress import promises_microphones
from dynarray_ros.ros.codecs.stamps import time_to_ns, time_to_seconds
from dynarray_ros.ros.node_base import declare_parameters, NodeBase
from dynarray_ros.ros.node_parameters import SOURCE_LOCALIZER
from dynarray_ros.ros.node_runner import run_node
from dynarray_ros.ros.pose_input import pose_buffer, PoseSubscription
from dynarray_ros.ros.settings_parameters import declare_settings
from dynarray_ros.ros.source_outputs import SourceOutputs
from dynarray_ros.ros.team_link import TeamLink


class SourceLocalizerNode(NodeBase):
    """rclpy wrapper of `SourceLocalizer` (see the module docstring)."""

    def __init__(self, node_name='source_localizer', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_parameters(self, SOURCE_LOCALIZER)
        path = self.param('array_file') or str(default_array_file())
        try:
            self.config = load_array_config(path)
            settings = {name: declare_settings(self, cls, self.config).value
                        for name, cls in SETTINGS_CLASSES.items()}
            self.localizer = SourceLocalizer.from_config(self.config, **settings)
        except (ArrayConfigError, GridTooLargeError) as exc:
            what = 'array file' if isinstance(exc, ArrayConfigError) else 'grid'
            self.get_logger().fatal(f'{what} refused: {exc}')
            raise
        self.world_frame = self.config.world_frame  # until the first pose fixes it (core.odometry_intake)
        self.names = self.config.names
        jump, confirm = float(self.param('time_jump')), int(self.param('time_confirm'))
        self.odometry = OdometryIntake(pose_buffer(self), self.config.world_frame, self.diag, self._warn,
                                       self._fix_world_frame)
        self.fusion = PacketFusion(self.localizer, self.config, self.odometry.poses, self._cv, self.diag,
                                   self._log, self._warn)
        self.intake = PacketIntake(AudioStreamMonitor(self.config.sample_rate, self.config.packet_samples,
                                                      rate_window_s=float(self.param('rate_window')),
                                                      resync_after=confirm, jump_s=jump),
                                   self.diag, self._warn)
        self.autosave = EvidenceAutosave(self.param('persist_path'), self.localizer.evidence, self.diag,
                                         self._log, self.fusion.lock)
        if not self.fusion.needs_odometry:  # no robot microphones: no packet waits for a pose
            self.odometry.check_frame('')   # so frames.world is fixed as the world frame at once
        self.tables = MicrophoneTableIntake(self.fusion.sighting, self.diag.count,
                                            {m.channel: m.name for m in self.config.microphones})
        self.progress = ImageProgress(jump, confirm)
        self.stall = StallWatch('audio packets')
        self._queue = PacketQueue(self._cv, self.progress)
        self.team = TeamLink.create(self, self.fusion.lock)  # None without robot_id (ros.team_link)
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         depth=int(self.param('audio_qos_depth')))
        self.create_subscription(PointCloud2, 'audio', self._on_audio, qos)
        PoseSubscription(self, self._on_pose, self._warn, 500)  # deep: bursts of fast replays
        self.create_subscription(PointCloud2, 'microphone_table', self._on_microphone_table, 50)
        self.create_subscription(MarkerArray, 'microphones', self._on_microphones, 50, raw=True)
        self.create_subscription(Header, 'microphones_progress', self._on_mic_progress, 50)
        self.outputs = SourceOutputs(self, self.config.grid, settings['extraction'])
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._progress_topic = self.resolve_topic_name('microphones_progress')
        self.start_diagnostics(self.param('diagnostics_period'))
        self.start_worker(self._work, 'source_localizer_worker')
        self.get_logger().info(
            f'array {path}: {len(self.names)} microphones ({", ".join(self.names)}), grid '
            f'{self.config.grid.shape} cells of {self.config.grid.resolution} m in {self.world_frame}')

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

    # ----------------------------------------------------------------- inputs (executor thread)
    def _on_pose(self, stamp_ns, frame_id, transform):
        if not self.odometry.check_frame(frame_id):
            return
        stamp = stamp_ns * 1e-9
        with self._cv:
            outcome = self.odometry.add(stamp, transform)
            self._queue.on_odometry(outcome, stamp, self.odometry.poses.span)
        self.odometry.report(stamp, outcome)

    def _fix_world_frame(self):  # once, before a packet is processed: microphones and saved grid in it
        self.world_frame = self.fusion.wireless.world_frame = self.odometry.world_frame
        self.autosave.restore(self.world_frame)

    def _on_microphone_table(self, msg):
        try:
            rows = microphone_table_rows(msg)
        except ValueError as exc:  # ConversionError
            self._warn('bad microphone tables', f'microphone_table refused: {exc}')
            return
        self.tables.take(time_to_seconds(msg.header.stamp), msg.header.frame_id, rows)
        self._microphones_arrived({time_to_ns(msg.header.stamp)})

    def _on_microphones(self, data):  # serialised: a huge array is refused before it is deserialised
        if self.tables.markers_ignored():  # positions come from microphone_table
            return
        entries, stamps, problem = read_microphones(data, int(self.param('max_markers')))
        if problem:
            self._warn('marker arrays capped', problem)
        for entry in entries:
            self.fusion.sighting(*entry)
        self._microphones_arrived(stamps)

    def _microphones_arrived(self, stamps):
        with self._cv:
            self._warn_missed(self.progress.on_microphones(stamps, time.monotonic(), self.param('mic_wait')))
            self._cv.notify_all()

    def _on_mic_progress(self, msg):
        with self._cv:
            missed = self.progress.on_progress(time_to_seconds(msg.stamp), time_to_ns(msg.stamp),
                                               promises_microphones(msg), time.monotonic(),
                                               self.param('mic_wait'))
            self._warn_missed(missed)
            self._cv.notify_all()

    def _warn_missed(self, notes):
        for key, message in self.progress.take_reports():
            self._warn(key, message)
        for n in notes:
            self._warn('promised microphones missing', n.missed_message(self.param('mic_wait')))

    def _on_audio(self, msg):
        arrival = time.monotonic()
        self.intake.received(arrival)
        self.stall.received(arrival)
        stamp = time_to_seconds(msg.header.stamp)
        if self.intake.oversize(stamp, msg.width, len(msg.data), int(self.param('max_packet_bytes'))):
            return
        try:
            packet = pointcloud2_to_audio(msg, expected_names=self.names)
        except ValueError as exc:  # AudioPacketError is a ValueError
            self.intake.refused(stamp, msg.width, str(exc))
            return
        usable = self.intake.accept(stamp, packet)
        if usable is None:
            return
        with self._cv:
            dropped = self._queue.put(QueuedPacket(stamp, *usable, arrival, msg.header.stamp),
                                      int(self.param('queue_size')), int(self.param('queue_bytes')))
        if dropped:
            self._warn('queue drops', f'processing cannot keep up: {dropped} oldest queued packet(s) dropped '
                       '(queue_size, queue_bytes)')

    def _on_reset(self, request, response):
        self.fusion.reset()
        self.outputs.identities.reset()
        if self.team is not None:
            self.team.own_reset()
        response.success, response.message = True, 'evidence grid cleared'
        self.get_logger().info('evidence grid cleared on request')
        return response

    # ----------------------------------------------------------------- worker thread
    def _work(self):
        while self.running:
            with self._cv:  # idle with evidence not yet extracted: wait for a packet or the extraction
                packet = ahead = None
                wait = self.fusion.schedule.wait_s(time.monotonic())
                if wait is not None and not len(self._queue):
                    self._cv.wait(wait)
                if wait is None or len(self._queue):
                    packet, ahead = self._queue.next(
                        self.is_running, float(self.param('odom_wait')), self.fusion.needs_odometry,
                        self._images_reported, float(self.param('mic_wait')), self._warn_missed,
                        float(self.param('progress_timeout')),
                        lambda m: self._warn('image progress timeouts', m))
                    if packet is None:
                        return
            if packet is None:
                self.run_guarded(lambda: self._publish(self.fusion.extract_pending(time.monotonic())),
                                 'extraction')
                continue
            if ahead:
                self.diag.count('packets ahead of the image stream')
            self.run_guarded(self._process, 'packet', packet)

    def held_bytes(self):  # the queued packets' samples
        return self._queue.nbytes

    def stall_detail(self):
        """Say what the head packet waits for (odometry or image progress), for a stall report."""
        return f'the head packet waits for {self._queue.waiting_for}' if self._queue.waiting_for else ''

    def _images_reported(self):
        return self.count_publishers(self._progress_topic) > 0

    def _process(self, packet):
        """Localize one packet, publish what it gave, then save the evidence when a save is due."""
        out = self.fusion.process(packet, float(self.param('robot_mic_sigma')),
                                  float(self.param('mic_timeout')), float(self.param('evidence_period')))
        self.stall.used(time.monotonic())
        if out is not None and self.team is not None:  # increments; the outputs come from the team grid
            out = self.team.after_packet(packet.stamp, out, packet.header_stamp)
        self._publish(out, team_done=True)
        self.autosave.save_when_due(float(self.param('persist_period')))

    def _publish(self, out, team_done=False):
        """Publish a `FusionOutput` (None: nothing); ``team_done``: the team link has made it already."""
        if out is None:
            return
        if self.team is not None and not team_done:
            out = self.team.team_output(out, out.packet.header_stamp)
        best = self.outputs.publish(out, self.world_frame, out.packet.header_stamp)
        if best is not None:
            self.fusion.source_published(best)
        if out.extracted:
            self.diag.latency('packet to source (wall)', time.monotonic() - out.packet.arrival)

    def update_diagnostics(self, now):
        """Sample the queue, the wireless microphones, the evidence and the image-progress publishers."""
        with self._cv:
            self.diag.set_value('queue length', len(self._queue))
            self.diag.set_value('audio ahead of image progress (s)', self.progress.clock_offset())
        self.fusion.sample_diagnostics()
        # whether packets are held for the image stream: this node's own view of the graph, which may
        # lag another node's after a start-up
        self.diag.set_value('image progress publishers', self.count_publishers(self._progress_topic))

    def destroy_node(self):
        """Stop the worker thread, save the evidence grid, then destroy the node."""
        self.stop_worker()
        if self.team is not None:
            self.team.close()
        self.autosave.save(final=True)
        return super().destroy_node()


def main(args=None):
    """Run the node (``ros2 run dynarray_ros source_localizer``; ROS arguments in ``args``/argv)."""
    return run_node('source_localizer', SourceLocalizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
