# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The visual microphone localizer: camera images of fiducials -> world positions of wireless microphones.

Subscribes ``image_raw`` (or ``image_raw/compressed``) + ``camera_info`` (`ros.image_input`) and ``odom``
(`ros.pose_input`: its frame is the world frame); runs the core `MicLocalizer` (detection, marker pose with
covariance, microphone offset, camera->base->world at the image stamp, tracking); publishes
``microphone_table`` (every microphone the tracker holds, `vision.located_microphones`), then ``microphones``
(a sphere per microphone seen in an image, a DELETE once unseen for ``tracker.mic_timeout_s``) and, after
every image finished (used or skipped), ``microphones_progress``, which a fusion node waits for. Duplicates
are taken once and counted; images before the first camera_info are held (`vision.image_intake`); images
wait for their odometry in a `vision.image_work_queue`; the worker processes them and publishes what
`vision.localization_report` picks from each result.
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy and cv2: one thread each
import sys
import time

from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from dynarray_ros.core.array_config import default_array_file, load_array_config
from dynarray_ros.core.odometry_intake import OdometryIntake
from dynarray_ros.core.stall_watch import StallWatch
from dynarray_ros.ros.codecs.camera_info import camera_info_to_dict
from dynarray_ros.ros.codecs.microphone_table import microphone_table, MicrophoneRow
from dynarray_ros.ros.codecs.microphones import lost_marker, track_markers
from dynarray_ros.ros.codecs.progress import progress_header
from dynarray_ros.ros.codecs.stamps import time_to_ns, time_to_seconds, to_time
from dynarray_ros.ros.image_input import checked_image, subscribe_camera
from dynarray_ros.ros.node_base import declare_parameters, NodeBase
from dynarray_ros.ros.node_parameters import MIC_LOCALIZER
from dynarray_ros.ros.node_runner import run_node
from dynarray_ros.ros.pose_input import pose_buffer, PoseSubscription
from dynarray_ros.ros.settings_parameters import declare_settings
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.fiducial_detection import DetectorSettings
from dynarray_ros.vision.image_intake import camera_info_intrinsics, ImageIntake
from dynarray_ros.vision.image_work_queue import ExpireTracks, ImageWork, ImageWorkQueue, SkippedImage
from dynarray_ros.vision.localization_report import event_report, id_warnings, published_tracks
from dynarray_ros.vision.located_microphones import located_microphones
from dynarray_ros.vision.marker_pose import MarkerPoseSettings
from dynarray_ros.vision.mic_localization import MicLocalizer
from dynarray_ros.vision.mic_tracking import TrackerSettings


class MicLocalizerNode(NodeBase):
    """rclpy wrapper of `MicLocalizer` (see the module docstring)."""

    def __init__(self, node_name='mic_localizer', **kwargs):
        super().__init__(node_name, **kwargs)
        declare_parameters(self, MIC_LOCALIZER)
        path = self.param('array_file') or str(default_array_file())
        self.config = load_array_config(path)
        self.world_frame = self.config.world_frame  # until the first pose fixes it (core.odometry_intake)
        channels = {m.name: m.channel for m in self.config.microphones if m.mount == 'fiducial'}
        settings = {cls.SECTION: declare_settings(self, cls, self.config).value
                    for cls in (DetectorSettings, MarkerPoseSettings, TrackerSettings)}
        self.localizer = MicLocalizer(self.config, detector=settings['detector'],
                                      pose=settings['marker_pose'], tracker=settings['tracker'])
        jump, confirm = float(self.param('time_jump')), int(self.param('time_confirm'))
        self.poses = pose_buffer(self)
        self.odometry = OdometryIntake(self.poses, self.config.world_frame, self.diag, self._warn)
        self.intake = ImageIntake(jump_s=jump, confirm=confirm)
        self.stall = StallWatch('images')
        self._queue = ImageWorkQueue()
        self._promised = None  # stamp of the image whose microphones were just published
        self.rectified = bool(self.param('rectified'))
        subscribe_camera(self, self._on_image, self._on_camera_info, self._warn)
        PoseSubscription(self, self._on_pose, self._warn, 500)  # deep: bursts of fast replays
        self.pub = self.create_publisher(MarkerArray, 'microphones', 10)
        self.pub_table = self.create_publisher(PointCloud2, 'microphone_table', 10)
        self.pub_progress = self.create_publisher(Header, 'microphones_progress', 10)
        self.start_diagnostics(float(self.param('diagnostics_period')))
        self.start_worker(self._work, 'mic_localizer_worker')
        fid = self.config.fiducials
        self.get_logger().info(f'array {path}: fiducial microphones {", ".join(sorted(channels)) or "none"} '
                               f'({fid.dictionary}, {fid.size} m)')

    # ----------------------------------------------------------------- inputs (executor thread)
    def _on_camera_info(self, msg):
        try:
            info, key, distorted = camera_info_intrinsics(camera_info_to_dict(msg), self.rectified)
            if distorted:
                self._warn('rectified but distorted camera_info', 'rectified is set but camera_info has '
                           'non-zero distortion D: taken as rectified (P, no distortion)')
            if not self.intake.new_camera_info(key):
                return  # the intrinsics in use (a copy, or the camera's next camera_info)
            camera = CameraModel.from_camera_info(info)
        except ValueError as exc:
            self._warn('bad camera_info', f'camera_info refused: {exc}')
            return
        with self._cv:
            held = self.intake.set_camera(camera, key)
        self.get_logger().info(f'camera model: {camera!r}')
        for m in held:  # images that came before the first camera_info
            self._accept_image(m, camera)

    def _on_pose(self, stamp_ns, frame_id, transform):
        if not self.odometry.check_frame(frame_id):
            return
        self.world_frame = self.odometry.world_frame
        stamp = stamp_ns * 1e-9
        tracker = self.localizer.tracker
        with self._cv:
            outcome = self.odometry.add(stamp, transform)
            self._queue.on_odometry(outcome, stamp, self.poses.span, bool(tracker.tracks),
                                    tracker.mic_timeout_s, time.monotonic())
            self._cv.notify_all()
        self.odometry.report(stamp, outcome)

    def _on_image(self, msg):
        stamp = msg.header.stamp
        self.stall.received(time.monotonic())
        arrival = self.intake.arrive(time_to_seconds(stamp), time_to_ns(stamp), msg.header.frame_id, msg.data,
                                     getattr(msg, 'width', 0), getattr(msg, 'height', 0),
                                     int(self.param('max_image_bytes')))
        if arrival.key:
            self._warn(arrival.key, arrival.message)
        if not arrival.take:
            return  # refused before it is held or decoded
        self.diag.count('images received')
        self.diag.tick('images', time.monotonic())
        with self._cv:
            self._queue.image_received(time_to_seconds(stamp))
            camera, given_up = self.intake.hold(msg, len(msg.data), int(self.param('queue_bytes')))
            for old in given_up:
                self._skip(old.header.stamp)
        if camera is None:
            self._warn('images without camera_info', 'image received before any valid camera_info: '
                       'cannot locate markers without intrinsics; held until camera_info arrives '
                       f'(at most {self.intake.max_held} images)')
            return
        self._accept_image(msg, camera)

    def _accept_image(self, msg, camera):  # decoded and size-checked, queued for its odometry
        decoded, refusal = checked_image(msg, camera)
        if refusal is not None:
            self._warn(*refusal)
            self._skip(msg.header.stamp)
            return
        work = ImageWork(time_to_seconds(msg.header.stamp), decoded, camera, time.monotonic(),
                         msg.header.stamp)
        with self._cv:
            if self._queue.make_room(int(self.param('queue_size')), int(self.param('queue_bytes')),
                                     work.nbytes):
                self._warn('image queue drops', 'image processing cannot keep up: oldest image(s) dropped')
            self._queue.add(work)
            self._cv.notify_all()

    def _skip(self, header_stamp):
        """Account for a refused image in order: progress is announced after the images queued before it."""
        with self._cv:
            self._queue.add(SkippedImage(time_to_seconds(header_stamp), time.monotonic(), header_stamp))
            self._cv.notify_all()

    # ----------------------------------------------------------------- worker thread
    def _next_item(self):
        """Block until an item is queued and, for an image, odometry covers it (or ``odom_wait`` passed)."""
        with self._cv:
            item, stale = self._queue.next(self._cv, self.is_running, float(self.param('odom_wait')),
                                           float(self.param('max_image_lag')))
            pose = None if item is None else self.poses.at(item.stamp)
        if stale and item is not None:
            self._warn('images skipped (stale)', f'image processing cannot keep up with the camera: {stale} '
                       f'image(s) waited more than max_image_lag and were skipped (a newer one waits)', stale)
        return item, pose

    def _work(self):
        while self.running:
            item, pose = self._next_item()
            if item is None:
                return
            if isinstance(item, ExpireTracks):
                self._expire(item.stamp)
                continue
            self.stall.used(time.monotonic())
            if isinstance(item, ImageWork):
                self.run_guarded(self._process, 'image', item, pose)
            if self.running:
                promised, self._promised = self._promised == item.stamp, None
                self.pub_progress.publish(progress_header(item.header_stamp, self.world_frame, promised))

    def _process(self, item, pose):
        if pose is None:
            self._warn('images without odometry', f'no odometry at image stamp {item.stamp:.3f} s: the robot '
                       'pose is unknown, image skipped')
            return
        start = time.monotonic()
        if self.localizer.camera is not item.camera:
            self.localizer.set_camera(item.camera)
        d = item.decoded
        result = self.localizer.process_image(d.gray, item.stamp, pose, mosaic=d.mosaic,
                                              bayer_pattern=d.bayer_pattern)
        self.diag.latency('processing', time.monotonic() - start)
        self.diag.latency('image to microphones (wall)', time.monotonic() - item.arrival)
        for w in result.warnings:
            self.get_logger().warning(w, throttle_duration_sec=5.0)
        for key, message in id_warnings(result):
            self._warn(key, message)
        markers = track_markers(published_tracks(result), self.world_frame, item.header_stamp)
        if self._publish(markers, result.events, item.header_stamp):
            self._promised = item.stamp  # the progress of this image promises these markers

    def _publish(self, markers, events, stamp):
        """Publish the table, ``markers`` and a DELETE per lost microphone, count and log ``events``."""
        rows = [MicrophoneRow(m.channel, m.position, m.covariance, m.age)
                for m in located_microphones(self.localizer.tracker, time_to_seconds(to_time(stamp)))]
        self.pub_table.publish(microphone_table(rows, self.world_frame, stamp))
        report = event_report(events, self.localizer.tracker.channels)
        out = MarkerArray(markers=markers + [lost_marker(name, channel, self.world_frame, stamp)
                                             for name, channel in report.lost])
        for counter, line in report.notes:
            self.diag.count(counter)
            self.get_logger().info(line)
        if out.markers:
            self.pub.publish(out)
        self.diag.set_value('microphones located', ', '.join(sorted(self.localizer.tracker.tracks)) or 'none')
        return bool(out.markers)

    def _expire(self, stamp):
        """No images for ``tracker.mic_timeout_s`` (odometry stamps): lose the stale tracks, send DELETEs."""
        self.localizer.tracker.expire(stamp)
        if self._publish([], self.localizer.tracker.pop_events(), stamp):
            self.diag.count('expired without images')

    def update_diagnostics(self, now):
        """Copy the localizer's counters and the queue length into the diagnostics."""
        for k, v in self.localizer.diagnostics().items():
            self.diag.set_value(k, v)
        with self._cv:
            self.diag.set_value('queue length', len(self._queue))

    def held_bytes(self):  # decoded images queued, raw ones held for a camera_info
        return self._queue.nbytes + self.intake.held_bytes

    def stall_detail(self):  # why images wait, for a stall report
        return 'no valid camera_info yet: images are held' if self.intake.camera is None else ''


def main(args=None):
    """Run the node (``ros2 run dynarray_ros mic_localizer``; ROS arguments in ``args``/argv)."""
    return run_node('mic_localizer', MicLocalizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
