# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The visual microphone localizer: camera images of fiducials -> world positions of wireless microphones.

Subscribes ``image_raw`` + ``camera_info`` (sensor-data QoS, so best-effort and reliable cameras both
connect) and ``odom`` (world<-base); runs the core `MicLocalizer` (detection, marker pose with covariance,
microphone offset, camera->base->world at the image stamp, tracking); publishes ``microphones``
(visualization_msgs/MarkerArray): per microphone seen in an image one SPHERE in the world frame, ``ns``
"microphones", ``id`` = channel, ``text`` = name, ``header.stamp`` = the image stamp, scale = 3 sigma per
axis from the position covariance; a DELETE once a microphone has not been seen for ``mic_timeout``.
After every image it has finished (used or skipped) it publishes ``microphones_progress``
(std_msgs/Header, stamp = that image's stamp) so a fusion node can wait for the microphones of a packet's
time before using it; its ``frame_id`` is the world frame, with ``#microphones`` appended when that
image's ``microphones`` MarkerArray was published before it (see `ros.progress`).

Images wait in a short queue for the odometry that covers their stamp; a worker thread processes them so
the subscriptions never block.
"""

from collections import deque
import sys
import threading
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from dynarray_ros.core.array_config import default_array_file, load_array_config
from dynarray_ros.core.diagnostics import Diagnostics, ERROR, WARN, WarningThrottle
from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.ros import conversions as conv
from dynarray_ros.ros.node_runner import describe as _desc, run_node
from dynarray_ros.ros.progress import progress_header
from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.fiducial_detection import DetectorSettings
from dynarray_ros.vision.marker_pose import MarkerPoseSettings
from dynarray_ros.vision.mic_localization import MicLocalizer
from dynarray_ros.vision.mic_tracking import TrackerSettings

MICROPHONE_NS = 'microphones'


def microphone_marker(name, channel, position, covariance, frame_id, stamp):
    """SPHERE of a located microphone: id = channel, text = name, scale = 3 sigma per axis (m)."""
    C = np.asarray(covariance, dtype=float)
    sig = np.sqrt(np.clip(np.diag(C), 0.0, None))
    m = conv.sphere_marker(MICROPHONE_NS, int(channel), frame_id, stamp, position, 1.0, text=str(name))
    m.scale.x, m.scale.y, m.scale.z = (float(3.0 * s) for s in sig)
    return m


class MicLocalizerNode(Node):
    """rclpy wrapper of `MicLocalizer` (see the module docstring)."""

    def __init__(self, node_name='mic_localizer', **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p('array_file', '', _desc('Array description YAML; empty: the installed config/array.yaml.',
                                  read_only=True))
        p('mic_timeout', 2.0, _desc('A microphone not seen for this long is lost and deleted (s).',
                                    0.01, 3600.0, read_only=True))
        p('odom_tolerance', 0.1, _desc('An image stamp may lie this far outside the buffered odometry and '
                                       'still take the nearest pose (s).', 0.0, 10.0, read_only=True))
        p('odom_wait', 1.0, _desc('Wall time an image waits for odometry covering its stamp (s).', 0.0, 30.0))
        p('corner_sigma_px', 0.3, _desc('Marker corner noise assumed for the pose covariance (px).',
                                        0.01, 20.0, read_only=True))
        p('queue_size', 100, _desc('Images waiting for processing; beyond this the oldest is dropped and '
                                   'counted.', 1, 1000, integer=True))
        p('max_image_lag', 0.0, _desc('An image that waited longer than this for the worker (wall s) is '
                                      'skipped, counted, while a newer one waits: bounds the lag when '
                                      'processing cannot keep up with the camera (a live robot: e.g. 1.0). '
                                      '0: never (every image is processed, as a replay needs for '
                                      'reproducible results).', 0.0, 3600.0))
        p('diagnostics_period', 1.0, _desc('Wall time between two /diagnostics messages (s).', 0.05, 60.0,
                                           read_only=True))
        p('warning_period', 5.0, _desc('A warning of one kind is logged at most this often (wall s); the '
                                       'number suppressed in between is given with the next one.', 0.0,
                                       3600.0))
        p('camera_gamma', 1.0, _desc('Encoding gamma of the camera, undone before the corner fits; a Bayer '
                                     'image\'s raw samples are linearized with it (1: linear, 2.2: '
                                     'sRGB-like).',
                                     0.2, 5.0, read_only=True))
        p('edge_offset_px', 0.0, _desc('Outward correction of the detected marker sides (px), as printed by '
                                       '`calibrate_camera refine-focal --fit-edge-offset`.', -3.0, 3.0,
                                       read_only=True))
        p('focal_rel_std', 0.002, _desc('One-sigma relative focal-length uncertainty of the calibration '
                                        '(0.002 = 0.2 %), added to the position covariance.', 0.0, 0.5,
                                        read_only=True))
        p('principal_point_std_px', 0.5, _desc('One-sigma principal-point uncertainty of the calibration '
                                               '(px), added to the position covariance.', 0.0, 200.0,
                                               read_only=True))

        gp = self.get_parameter
        path = gp('array_file').value or str(default_array_file())
        self.config = load_array_config(path)
        self.world_frame = self.config.world_frame
        channels = {m.name: m.channel for m in self.config.microphones if m.mount == 'fiducial'}
        self.localizer = MicLocalizer(
            self.config,
            detector=DetectorSettings(camera_gamma=float(gp('camera_gamma').value),
                                      edge_offset_px=float(gp('edge_offset_px').value)),
            pose=MarkerPoseSettings(corner_sigma_px=float(gp('corner_sigma_px').value),
                                    focal_rel_std=float(gp('focal_rel_std').value),
                                    principal_point_std_px=float(gp('principal_point_std_px').value)),
            tracker=TrackerSettings(mic_timeout_s=float(gp('mic_timeout').value)))
        self.poses = PoseBuffer(tolerance_s=float(gp('odom_tolerance').value))
        self.diag = Diagnostics(f'dynarray_ros: {self.get_name()}',
                                hardware_id=self.get_fully_qualified_name())
        self._camera = None
        self._camera_key = None
        self._queue = deque()
        self._cv = threading.Condition()
        self._warnings = WarningThrottle()
        self._running = True
        self._last_odom_stamp = -float('inf')
        self._last_image_stamp = float('inf')  # no image yet: nothing to expire
        self._expiry_queued = False
        self._published = set()  # channels with a live sphere

        # sensor-data QoS (best effort: best-effort and reliable cameras both connect), with a deeper
        # history than its 5 so a burst of a faster-than-real-time replay is not dropped; plus a reliable
        # twin that only reliable publishers match, so their images arrive without loss (copies that come
        # twice are recognised by their stamp)
        sensor = QoSProfile(reliability=qos_profile_sensor_data.reliability,
                            durability=qos_profile_sensor_data.durability,
                            history=HistoryPolicy.KEEP_LAST, depth=20)
        reliable = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                              depth=20)
        for qos in (sensor, reliable):
            self.create_subscription(Image, 'image_raw', self._on_image, qos)
            self.create_subscription(CameraInfo, 'camera_info', self._on_camera_info, qos)
        self._seen_images = deque(maxlen=200)  # stamps (ns) of recent images, to drop the second copy
        self._seen_infos = deque(maxlen=200)
        self._held = deque(maxlen=10)  # images waiting for the first camera_info
        self._msg_stamps = {}  # float stamp -> header stamp of queued images
        self.create_subscription(Odometry, 'odom', self._on_odom, 500)  # deep: bursts of fast replays
        self.pub = self.create_publisher(MarkerArray, 'microphones', 10)
        self.pub_progress = self.create_publisher(Header, 'microphones_progress', 10)
        self._promised = None  # stamp of the image whose microphones were just published
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(gp('diagnostics_period').value), self._publish_diagnostics, clock=self._wall)
        self._worker = threading.Thread(target=self._work, name='mic_localizer_worker', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'array {path}: fiducial microphones {", ".join(sorted(channels)) or "none"} '
            f'({self.config.fiducials.dictionary}, {self.config.fiducials.size} m)')

    # ----------------------------------------------------------------- inputs (executor thread)
    def _warn(self, key, message):
        """Count ``key``, raise the status to WARN and log ``message`` (at most every ``warning_period``)."""
        now = time.monotonic()
        self.diag.count(key)
        self.diag.report(WARN, key, now)
        suppressed = self._warnings.admit(key, now, float(self.get_parameter('warning_period').value))
        if suppressed is not None:
            more = f' ({suppressed} more since the last report)' if suppressed else ''
            self.get_logger().warning(message + more)

    def _on_camera_info(self, msg):
        seen = (conv.time_to_ns(msg.header.stamp), msg.header.frame_id)
        if seen in self._seen_infos:
            return  # the same message through the other subscription
        self._seen_infos.append(seen)
        key = (msg.width, msg.height, tuple(msg.k), tuple(msg.d), msg.distortion_model)
        if key == self._camera_key:
            return
        try:
            camera = CameraModel.from_camera_info(conv.camera_info_to_dict(msg))
        except ValueError as exc:
            self._warn('bad camera_info', f'camera_info refused: {exc}')
            return
        with self._cv:
            self._camera = camera
            self._camera_key = key
            held = list(self._held)
            self._held.clear()
        self.get_logger().info(f'camera model: {camera!r}')
        for m in held:  # images that came before the first camera_info
            self._accept_image(m, camera)

    def _on_odom(self, msg):
        try:
            stamp_ns, transform = conv.odometry_to_transform(msg)
        except ValueError as exc:
            self._warn('bad odometry', f'odometry refused: {exc}')
            return
        stamp = stamp_ns * 1e-9
        with self._cv:
            self.poses.add(stamp, transform)
            self._last_odom_stamp = max(self._last_odom_stamp, stamp)
            # the camera went quiet: tracks must still time out (in the data's own time)
            if (not self._expiry_queued and self.localizer.tracker.tracks
                    and stamp - self._last_image_stamp > self.localizer.tracker.mic_timeout_s):
                self._queue.append((stamp, None, 'expire', time.monotonic()))
                self._expiry_queued = True
            self._cv.notify_all()

    def _on_image(self, msg):
        key = (conv.time_to_ns(msg.header.stamp), msg.header.frame_id)
        if key in self._seen_images:
            return  # the same image through the other subscription
        self._seen_images.append(key)
        self.diag.count('images received')
        self.diag.tick('images', time.monotonic())
        self._last_image_stamp = conv.time_to_seconds(msg.header.stamp)
        with self._cv:
            camera = self._camera
            if camera is None:
                if len(self._held) == self._held.maxlen:
                    self._skip(conv.time_to_seconds(self._held[0].header.stamp))
                self._held.append(msg)
        if camera is None:
            self._warn('images without camera_info', 'image received before any valid camera_info: '
                       'cannot locate markers without intrinsics; held until camera_info arrives '
                       f'(at most {self._held.maxlen} images)')
            return
        self._accept_image(msg, camera)

    def _accept_image(self, msg, camera):
        stamp = self._remember_stamp(msg.header.stamp)
        try:
            decoded = conv.image_to_gray(msg)
        except ValueError as exc:  # ImageEncodingError is a ValueError
            self._warn('bad images', f'image refused: {exc}')
            self._skip(stamp)
            return
        gray = decoded.gray
        if (gray.shape[1], gray.shape[0]) != (camera.width, camera.height):
            self._warn('image size mismatch', f'image is {gray.shape[1]}x{gray.shape[0]} but camera_info '
                       f'says {camera.width}x{camera.height}; image skipped')
            self._skip(stamp)
            return
        with self._cv:
            if len(self._queue) >= int(self.get_parameter('queue_size').value):
                self._queue.popleft()
                self._warn('image queue drops', 'image processing cannot keep up: oldest image dropped')
            # the decoded image: a Bayer image keeps its raw mosaic for the corner refinement
            self._enqueue((stamp, decoded, camera, time.monotonic()))
            self._cv.notify_all()

    # ----------------------------------------------------------------- worker thread
    def _next_image(self):
        with self._cv:
            while self._running and not self._queue:
                self._cv.wait(0.2)
            if not self._running:
                return None
            stale = self._drop_stale()
            stamp, gray, _, arrival = self._queue[0]
            deadline = arrival + float(self.get_parameter('odom_wait').value)
            while (self._running and gray is not None and self._last_odom_stamp < stamp
                   and time.monotonic() < deadline):
                self._cv.wait(min(0.05, max(1e-3, deadline - time.monotonic())))
            if not self._running:
                return None
            item = self._queue.popleft()
            pose = self.poses.at(item[0])
        if stale:
            self.diag.count('images skipped (stale)', stale - 1)
            self._warn('images skipped (stale)', f'image processing cannot keep up with the camera: {stale} '
                       f'image(s) waited more than max_image_lag and were skipped (a newer one waits)')
        return item + (pose,)

    def _drop_stale(self):
        """Turn queued images older than ``max_image_lag`` into progress-only items; return how many."""
        lag = float(self.get_parameter('max_image_lag').value)
        if lag <= 0.0:
            return 0
        now = time.monotonic()
        # only while a newer image waits: the newest is always processed
        images = [i for i, it in enumerate(self._queue) if it[1] is not None and it[2] != 'expire']
        n = 0
        for i in images[:-1]:
            stamp, _, _, arrival = self._queue[i]
            if now - arrival <= lag:
                break
            self._queue[i] = (stamp, None, None, arrival)   # its progress is still announced in order
            n += 1
        return n

    def _work(self):
        while self._running:
            item = self._next_image()
            if item is None:
                return
            if item[2] == 'expire':
                self._expire(item[0])
                continue
            try:
                if item[1] is not None:  # None: a refused image, only its progress is announced
                    self._process(*item)
            except Exception as exc:  # noqa: BLE001 - a bug must not kill the worker; say it loudly
                self.diag.count('processing errors')
                self.diag.report(ERROR, 'processing error', time.monotonic())
                self.get_logger().error(f'image processing failed: {type(exc).__name__}: {exc}',
                                        throttle_duration_sec=5.0)
            if self._running:
                self._progress(item[0])

    def _enqueue(self, item):
        """Queue an image item in stamp order (the two subscriptions may deliver out of order)."""
        i = len(self._queue)
        while i > 0 and self._queue[i - 1][0] > item[0] and self._queue[i - 1][2] != 'expire':
            i -= 1
        self._queue.insert(i, item)

    def _remember_stamp(self, msg_stamp):
        """Float seconds of a header stamp, remembered so outputs carry the exact original stamp."""
        stamp = conv.time_to_seconds(msg_stamp)
        with self._cv:
            self._msg_stamps[stamp] = msg_stamp
            while len(self._msg_stamps) > 1000:
                self._msg_stamps.pop(next(iter(self._msg_stamps)))
        return stamp

    def _original_stamp(self, stamp):
        """Return the header stamp an image of float ``stamp`` (s) arrived with (Time), else the float."""
        with self._cv:
            return self._msg_stamps.get(stamp, stamp)

    def _skip(self, stamp):
        """Account for a refused image in order: progress is announced after the images queued before it."""
        with self._cv:
            self._enqueue((stamp, None, None, time.monotonic()))
            self._cv.notify_all()

    def _progress(self, stamp):
        """Announce that every image up to ``stamp`` (s) has been dealt with."""
        with self._cv:
            msg_stamp = self._msg_stamps.pop(stamp, None)
        if msg_stamp is None:
            msg_stamp = conv.seconds_to_time(stamp)
        promised, self._promised = self._promised == stamp, None
        self.pub_progress.publish(progress_header(msg_stamp, self.world_frame, promised))

    def _process(self, stamp, decoded, camera, arrival, pose):
        if pose is None:
            self._warn('images without odometry', f'no odometry at image stamp {stamp:.3f} s: the robot pose '
                       'is unknown, image skipped')
            return
        start = time.monotonic()
        if self.localizer.camera is not camera:
            self.localizer.set_camera(camera)
        result = self.localizer.process_image(decoded.gray, stamp, pose, mosaic=decoded.mosaic,
                                              bayer_pattern=decoded.bayer_pattern)
        self.diag.latency('processing', time.monotonic() - start)
        self.diag.latency('image to microphones (wall)', time.monotonic() - arrival)
        for w in result.warnings:
            self.get_logger().warning(w, throttle_duration_sec=5.0)
        if result.unknown_ids:
            self._warn('unknown marker ids', 'markers not in the array file (ignored): '
                       + ', '.join(str(i) for i in result.unknown_ids))
        if result.duplicate_ids:
            self._warn('duplicate marker ids', 'marker ids seen more than once in one image (ambiguous, not '
                       'used): ' + ', '.join(str(i) for i in result.duplicate_ids))
        out = MarkerArray()
        for name, track in result.tracks.items():
            loc = next((x for x in result.located if x.name == name), None)
            if loc is None or track is None:
                continue
            out.markers.append(microphone_marker(name, track.channel, track.position, track.covariance,
                                                 self.world_frame, self._original_stamp(stamp)))
            self._published.add(int(track.channel))
        self._add_events(out, result.events, stamp)
        if out.markers:
            self.pub.publish(out)
            self._promised = stamp  # the progress of this image promises these markers
        self.diag.set_value('microphones located', ', '.join(sorted(self.localizer.tracker.tracks)) or 'none')

    def _add_events(self, out, events, stamp):
        """Append a DELETE per lost microphone (stamped ``stamp`` s) to ``out``; count and log events."""
        for ev in events:
            if ev.kind == 'lost':
                channel = self.localizer.tracker.channels.get(ev.name)
                if channel is None:
                    continue
                m = conv.delete_marker(MICROPHONE_NS, channel, self.world_frame, self._original_stamp(stamp))
                m.text = ev.name
                out.markers.append(m)
                self._published.discard(int(channel))
                self.diag.count('microphones lost')
                self.get_logger().info(f'microphone {ev.name} lost (not seen for mic_timeout)')
            elif ev.kind in ('new', 'moved'):
                self.diag.count(f'microphones {ev.kind}')
                self.get_logger().info(f'microphone {ev.name}: {ev.kind}')

    def _expire(self, stamp):
        """No images for mic_timeout (by the odometry's stamps): lose the stale tracks, send DELETEs."""
        self._expiry_queued = False
        self.localizer.tracker.expire(stamp)
        out = MarkerArray()
        self._add_events(out, self.localizer.tracker.pop_events(), stamp)
        if out.markers:
            self.pub.publish(out)
            self.diag.count('expired without images')
        self.diag.set_value('microphones located', ', '.join(sorted(self.localizer.tracker.tracks)) or 'none')

    def _publish_diagnostics(self):
        now = time.monotonic()
        for k, v in self.localizer.diagnostics().items():
            self.diag.set_value(k, v)
        with self._cv:
            self.diag.set_value('queue length', len(self._queue))
        self.pub_diag.publish(conv.diagnostic_array([self.diag.status(now)], self.get_clock().now().to_msg()))

    def destroy_node(self):
        """Stop the worker thread, then destroy the node."""
        with self._cv:
            self._running = False
            self._cv.notify_all()
        self._worker.join(timeout=5.0)
        return super().destroy_node()


def main(args=None):
    """Run the node (``ros2 run dynarray_ros mic_localizer``; ROS arguments in ``args``/argv)."""
    return run_node('mic_localizer', MicLocalizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
