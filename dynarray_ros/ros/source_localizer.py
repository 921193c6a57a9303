# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node: audio packets + microphone positions -> evidence grid -> most likely sound source.

Subscribes ``audio`` (sensor_msgs/PointCloud2, reliable), ``odom`` (nav_msgs/Odometry, world<-base) and
``microphones`` (visualization_msgs/MarkerArray of located wireless microphones); publishes ``source``
(geometry_msgs/PointStamped), ``sources`` (MarkerArray), ``evidence_grid`` (PointCloud2 x, y, z,
intensity) and ``/diagnostics``; offers ``~/reset`` (std_srvs/Trigger).

Everything works from message stamps: robot microphone positions come from the odometry interpolated at
the packet stamp, wireless microphone positions from the latest ``microphones`` observation at or before
the packet stamp (within ``mic_timeout``; a DELETE marks the microphone lost from its stamp on). The
subscription callback only decodes and queues; a worker thread runs the core `SourceLocalizer`, so a slow
computation shows up as queue latency (and, past ``queue_size``, counted drops) in the diagnostics instead
of lost or blocked messages. A packet waits until odometry covers its stamp (at most ``odom_wait`` wall
time) and, when a mic_localizer publishes ``microphones_progress``, until the images up to its stamp have
been processed (while that stream advances: ``mic_wait``), so replays at any speed use the same inputs.
A progress that promises the ``microphones`` of its image (`ros.codecs.progress`) counts only once those have
arrived too (they travel on another topic and may come later), or ``mic_wait`` after it, counted as
``promised microphones missing``.
"""

from dynarray_ros.core import blas_threads  # noqa: F401,I100 - before numpy: one BLAS thread
from collections import deque
import math
import re
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from dynarray_ros.acoustics import grid_persistence
from dynarray_ros.acoustics.array_geometry import analyze_geometry
from dynarray_ros.acoustics.evidence_grid import logit, sigmoid
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.audio.stream_health import AudioStreamMonitor
from dynarray_ros.core.array_config import ArrayConfigError, default_array_file, load_array_config
from dynarray_ros.core.diagnostics import Diagnostics, ERROR, WARN, WarningThrottle
from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridTooLargeError
from dynarray_ros.ros.codecs.audio import pointcloud2_to_audio
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array
from dynarray_ros.ros.codecs.evidence_grid import evidence_cloud
from dynarray_ros.ros.codecs.odometry import odometry_to_transform
from dynarray_ros.ros.codecs.sources import point_stamped, sources_marker_array
from dynarray_ros.ros.codecs.stamps import time_to_ns, time_to_seconds
from dynarray_ros.ros.node_runner import describe as _desc, run_node
from dynarray_ros.ros.codecs.progress import promises_microphones

MICROPHONE_NS = 'microphones'
INTENSITY_MODES = ('probability', 'log_odds', 'relative')
#: widths (samples) beyond which a refused packet's stamp is not trusted for the stream check either
MAX_PACKET_SAMPLES = 1 << 20
#: metres a microphone in use may move before its geometry is analysed again
GEOMETRY_MOVE = 0.1
#: stream_health event kind -> (diagnostics counter, refused)
STREAM_COUNTERS = {'gap': 'audio gaps', 'overlap': 'overlapping packets', 'duplicate': 'duplicate stamps',
                   'backwards': 'stamps backwards', 'resync': 'stream resyncs',
                   'rate_mismatch': 'sample rate mismatches'}


class WirelessMicrophoneStore:
    """
    Recent world positions of wireless microphones, as received on ``microphones``.

    Thread-safe. Entries are (stamp s, position (3,) m or None for "lost", sigma m, channel), kept in stamp
    order; `at(stamp, timeout)` returns, per microphone, the latest entry at or before ``stamp`` if it is a
    position seen within ``timeout`` s.
    """

    def __init__(self, history=64):
        self._obs = {}
        self._history = int(history)
        self._lock = threading.Lock()

    def _insert(self, name, entry):
        obs = self._obs.setdefault(name, deque(maxlen=self._history))
        if obs and entry[0] < obs[-1][0]:  # out of order: keep the history sorted by stamp
            items = sorted(list(obs) + [entry], key=lambda e: e[0])
            obs.clear()
            obs.extend(items[-self._history:])
        else:
            obs.append(entry)

    def add(self, name, channel, stamp, position, sigma):
        """Record one observation (stamp s, position (3,) m, isotropic sigma m)."""
        with self._lock:
            self._insert(name, (float(stamp), np.asarray(position, dtype=float), float(sigma), int(channel)))

    def remove(self, name, stamp):
        """Mark a microphone lost from ``stamp`` (s) on (its marker was deleted)."""
        with self._lock:
            if name in self._obs:
                self._insert(name, (float(stamp), None, 0.0, -1))

    def clear(self):
        """Forget every microphone."""
        with self._lock:
            self._obs.clear()

    def names(self):
        """Names whose latest entry is a position (not lost)."""
        with self._lock:
            return sorted(n for n, obs in self._obs.items() if obs and obs[-1][1] is not None)

    def at(self, stamp, timeout):
        """Return {name: (position (3,), sigma, channel)} of the latest sightings at or before ``stamp``."""
        out = {}
        with self._lock:
            for name, obs in self._obs.items():
                for s, p, sig, ch in reversed(obs):
                    if s <= stamp:
                        if p is not None and stamp - s <= timeout:
                            out[name] = (p, sig, ch)
                        break
        return out


class SourceLocalizerNode(Node):
    """rclpy wrapper of `SourceLocalizer` (see the module docstring)."""

    def __init__(self, node_name='source_localizer', **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.declare_parameter
        p('array_file', '', _desc('Array description YAML; empty: the installed config/array.yaml.',
                                  read_only=True))
        p('mic_timeout', 2.0, _desc('A wireless microphone position is used for a packet when it was seen '
                                    'within this many seconds of the packet stamp (s).', 0.0, 3600.0))
        p('odom_tolerance', 0.1, _desc('A packet stamp may lie this far outside the buffered odometry and '
                                       'still take the nearest pose (s).', 0.0, 10.0, read_only=True))
        p('odom_wait', 1.0, _desc('Wall time a packet waits for odometry that covers its stamp before it is '
                                  'processed with what is there (s).', 0.0, 30.0))
        p('mic_wait', 2.0, _desc('When `microphones_progress` has a publisher, a packet waits until the '
                                 'images up to its stamp are processed, as long as that progress last '
                                 'advanced less than this wall time ago (s).', 0.0, 60.0))
        p('robot_mic_sigma', 0.005, _desc('Position uncertainty of robot-mounted microphones (m).', 0.0, 1.0))
        p('min_log_likelihood', 0.0, _desc('Acceptance threshold on the best cluster\'s combined '
                                           'log-likelihood L_c before `source` is published.', -1e9, 1e12))
        p('cluster_fraction', 0.9, _desc('Cells below this fraction of the maximum are discarded before '
                                         'clustering.', 0.0, 1.0, read_only=True))
        p('forgetting', 0.0, _desc('Per-update decay of the log-odds towards 0 (0: keep everything; for '
                                   'moving sources).', 0.0, 0.999, read_only=True))
        p('evidence_period', 1.0, _desc('Minimum stamp time between two `evidence_grid` clouds (s).',
                                        0.0, 3600.0))
        p('evidence_threshold', 0.6, _desc('Cells with a probability above this go into `evidence_grid`.',
                                           0.0, 1.0))
        p('queue_size', 2000, _desc('Packets buffered between the subscription and the worker; beyond this '
                                    'the oldest are dropped and counted.', 1, 1000000, integer=True))
        p('audio_qos_depth', 200, _desc('Depth of the reliable `audio` subscription.', 10, 100000,
                                        integer=True, read_only=True))
        p('diagnostics_period', 1.0, _desc('Wall time between two /diagnostics messages (s).', 0.05, 60.0,
                                           read_only=True))
        p('warning_period', 5.0, _desc('A warning of one kind is logged at most this often (wall s); the '
                                       'number suppressed in between is given with the next one.', 0.0,
                                       3600.0))
        p('persist_path', '', _desc('File the evidence grid is saved to (atomically, every `persist_period` '
                                    'and at shutdown) and restored from at start; empty: no persistence.',
                                    read_only=True))
        p('persist_period', 30.0, _desc('Wall time between two saves of the evidence grid (s).',
                                        0.1, 86400.0))
        p('rate_window', 10.0, _desc('Gap-free stream time over which the sample rate implied by the audio '
                                     'stamps is compared with the array file\'s (s).', 0.5, 3600.0,
                                     read_only=True))
        p('evidence_intensity', 'probability', _desc(
            'What `evidence_grid` carries in its intensity field: "probability" (the occupancy probability), '
            '"log_odds" (the raw log-odds, which keep their contrast where probabilities saturate at 1) or '
            '"relative" (log-odds over the grid maximum, clipped to [0, 1]).'))
        p('max_sources', 10, _desc('Clusters shown in `sources`.', 1, 1000, integer=True))

        mode = self.get_parameter('evidence_intensity').value
        if mode not in INTENSITY_MODES:
            raise ValueError(f'parameter evidence_intensity: {mode!r} is not one of '
                             f'{", ".join(INTENSITY_MODES)}')
        self.add_on_set_parameters_callback(self._check_parameters)
        path = self.get_parameter('array_file').value or str(default_array_file())
        try:
            self.config = load_array_config(path)
        except ArrayConfigError as exc:
            self.get_logger().fatal(f'array file refused: {exc}')
            raise
        gp = self.get_parameter
        try:
            self.localizer = SourceLocalizer.from_config(self.config,
                                                         forgetting=float(gp('forgetting').value),
                                                         fraction=float(gp('cluster_fraction').value))
        except GridTooLargeError as exc:
            self.get_logger().fatal(f'grid refused: {exc}')
            raise
        self.world_frame = self.config.world_frame
        self.robot_mics = [m for m in self.config.microphones if m.mount == 'robot']
        self.names = self.config.names
        self.channel_of = {m.name: m.channel for m in self.config.microphones}
        self.poses = PoseBuffer(tolerance_s=gp('odom_tolerance').value)
        # sightings for the packets still queued: 1024 per microphone is 34 s of stamps at 30 images/s (at
        # least the odometry buffer's 30 s), 341 s at 3/s; 64 (21 s at 3/s) is less than a lagging node falls
        # behind (measured in bench/soak.py on a loaded machine)
        self.wireless = WirelessMicrophoneStore(history=1024)
        self.diag = Diagnostics(f'dynarray_ros: {self.get_name()}',
                                hardware_id=self.get_fully_qualified_name())
        self.stream = AudioStreamMonitor(self.config.sample_rate, self.config.packet_samples,
                                         rate_window_s=float(gp('rate_window').value))
        self._geometry_set = None  # (names, positions (n, 3)) of the last analysis
        self._geometry_verdict = None
        self._persist_path = gp('persist_path').value
        self._saved_updates = None
        self._last_save = time.monotonic()
        if self._persist_path:
            self._load_evidence()
        self._queue = deque()
        self._cv = threading.Condition()
        self._warnings = WarningThrottle()
        self._running = True
        self._state_lock = threading.Lock()  # guards the localizer against reset during processing
        self._last_evidence_stamp = -math.inf
        self._last_odom_stamp = -math.inf
        self._mic_progress = -math.inf
        self._mic_progress_wall = -math.inf
        # progress messages not yet applied: (stamp s, stamp ns, promises microphones, wall arrival)
        self._progress_pending = deque()
        self._mic_stamps_seen = deque(maxlen=256)  # header stamps (ns) of recent `microphones` markers

        audio_qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                               depth=int(gp('audio_qos_depth').value))
        self.create_subscription(PointCloud2, 'audio', self._on_audio, audio_qos)
        self.create_subscription(Odometry, 'odom', self._on_odom, 500)  # deep: bursts of fast replays
        self.create_subscription(MarkerArray, 'microphones', self._on_microphones, 50)
        self.create_subscription(Header, 'microphones_progress', self._on_mic_progress, 50)
        self.pub_source = self.create_publisher(PointStamped, 'source', 10)
        self.pub_sources = self.create_publisher(MarkerArray, 'sources', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.pub_evidence = self.create_publisher(PointCloud2, 'evidence_grid', latched)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._progress_topic = self.resolve_topic_name('microphones_progress')
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(gp('diagnostics_period').value, self._publish_diagnostics, clock=self._wall)
        self._worker = threading.Thread(target=self._work, name='source_localizer_worker', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'array {path}: {len(self.names)} microphones ({", ".join(self.names)}), grid '
            f'{self.config.grid.shape} cells of {self.config.grid.resolution} m in {self.world_frame}')

    def _load_evidence(self):
        """Restore the evidence grid from ``persist_path`` (a refused file is set aside, never used)."""
        result = grid_persistence.load_evidence(self._persist_path, self.localizer.evidence)
        self.diag.set_value('persistence', result.status)
        self.diag.set_value('persistence message', result.message)
        if result.status in (grid_persistence.CORRUPT, grid_persistence.MISMATCHED):
            self.diag.count('saved grid refused')
            self.diag.report(WARN, f'saved evidence grid {result.status}', time.monotonic())
            self.get_logger().warning(result.message)
        else:
            self.get_logger().info(result.message)
        self._saved_updates = int(self.localizer.evidence.n_updates) if result.loaded else None

    def _save_evidence(self, final=False):
        """Save the evidence grid to ``persist_path`` when it changed since the last save."""
        if not self._persist_path:
            return
        with self._state_lock:
            updates = int(self.localizer.evidence.n_updates)
            if updates == self._saved_updates or (updates == 0 and self._saved_updates is None):
                return  # unchanged, or nothing learnt yet (no empty file written over a missing one)
            try:
                grid_persistence.save_evidence(self._persist_path, self.localizer.evidence)
            except (OSError, TypeError) as exc:  # PersistError is an OSError
                self.diag.count('evidence save failures')
                self.diag.report(ERROR, 'evidence grid not saved', time.monotonic())
                self.get_logger().error(f'evidence grid not saved: {exc}', throttle_duration_sec=30.0)
                return
        self._saved_updates = updates
        self.diag.count('evidence saves')
        self.diag.set_value('saved evidence updates', updates)
        if final:
            self.get_logger().info(f'evidence grid saved to {self._persist_path} ({updates} updates)')

    def _check_parameters(self, params):
        for prm in params:
            if prm.name == 'evidence_intensity' and prm.value not in INTENSITY_MODES:
                return SetParametersResult(successful=False, reason=f'evidence_intensity must be one of '
                                           f'{", ".join(INTENSITY_MODES)}, got {prm.value!r}')
        return SetParametersResult(successful=True)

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

    def _on_odom(self, msg):
        try:
            stamp_ns, transform = odometry_to_transform(msg)
        except (ValueError, TypeError) as exc:
            self._warn('bad odometry', f'odometry refused: {exc}')
            return
        if msg.header.frame_id and msg.header.frame_id != self.world_frame:
            self._warn('odometry in wrong frame',
                       f'odometry frame {msg.header.frame_id!r} is not the world frame {self.world_frame!r}; '
                       'used as if it were')
        stamp = stamp_ns * 1e-9
        with self._cv:
            outcome = self.poses.add(stamp, transform)
            rejection = self.poses.last_rejection
            if outcome != 'jump':
                self._last_odom_stamp = max(self._last_odom_stamp, stamp)
            self._cv.notify_all()
        if outcome == 'jump':
            self._warn('odometry jumps', f'odometry refused: {rejection} at stamp {stamp:.6f} s')
            return
        if outcome == 'relocalized':
            self._warn('odometry relocalizations', f'odometry re-localised: the jump persisted '
                       f'({rejection}); accepted, no pose is interpolated across it')
        self.diag.count('odometry messages')

    def _on_microphones(self, msg):
        self._take_microphones(msg)
        stamps = {time_to_ns(m.header.stamp) for m in msg.markers if m.ns == MICROPHONE_NS}
        with self._cv:
            self._mic_stamps_seen.extend(stamps)
            self._apply_progress(time.monotonic())
            self._cv.notify_all()

    def _take_microphones(self, msg):
        for m in msg.markers:
            if m.ns != MICROPHONE_NS:
                continue
            if m.action in (m.DELETE, m.DELETEALL):
                if m.action == m.DELETEALL:
                    self.wireless.clear()
                    continue
                name = m.text or self._name_of_channel(m.id)
                if name:
                    self.wireless.remove(name, time_to_seconds(m.header.stamp))
                    self.diag.count('microphones lost')
                continue
            name = m.text or self._name_of_channel(m.id)
            if name not in self.channel_of:
                self._warn('unknown microphones', f'microphone marker id {m.id} text {m.text!r}: not a '
                           'microphone of the array file; ignored')
                continue
            if m.header.frame_id and m.header.frame_id != self.world_frame:
                self._warn('microphones in wrong frame', f'microphone {name}: frame {m.header.frame_id!r} is '
                           f'not the world frame {self.world_frame!r}; ignored')
                continue
            pos = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
            scale = np.array([m.scale.x, m.scale.y, m.scale.z])
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(scale))):
                self._warn('bad microphone markers',
                           f'microphone {name}: non-finite position or scale; ignored')
                continue
            sigma = float(np.sqrt(np.mean((scale / 3.0) ** 2)))  # scale is 3 sigma per axis
            self.wireless.add(name, self.channel_of[name], time_to_seconds(m.header.stamp), pos, sigma)
            self.diag.count('microphone observations')

    def _on_mic_progress(self, msg):
        now = time.monotonic()
        with self._cv:
            self._progress_pending.append((time_to_seconds(msg.stamp), time_to_ns(msg.stamp),
                                           promises_microphones(msg), now))
            self._mic_progress_wall = now
            self._apply_progress(now)
            self._cv.notify_all()

    def _apply_progress(self, now):
        """
        Advance the image progress over the pending progress messages whose promise is kept (under _cv).

        A progress that promises a ``microphones`` MarkerArray of its stamp (`ros.codecs.progress`) may arrive
        before that array: it is held, with everything after it, until the array is here, or for at most
        ``mic_wait`` wall seconds (then counted as ``promised microphones missing`` and applied anyway).
        """
        limit = float(self.get_parameter('mic_wait').value)
        while self._progress_pending:
            stamp, ns, promised, arrival = self._progress_pending[0]
            if promised and ns not in self._mic_stamps_seen:
                if now - arrival < limit:
                    return
                self._warn('promised microphones missing',
                           f'microphones_progress at {stamp:.6f} s promised microphones that did not arrive '
                           f'within mic_wait ({limit} s); going on without them')
            self._progress_pending.popleft()
            self._mic_progress = max(self._mic_progress, stamp)

    def _name_of_channel(self, channel):
        for n, c in self.channel_of.items():
            if c == channel:
                return n
        return None

    def _on_audio(self, msg):
        arrival = time.monotonic()
        self.diag.tick('audio packets', arrival)
        self.diag.count('audio packets received')
        stamp = time_to_seconds(msg.header.stamp)
        try:
            packet = pointcloud2_to_audio(msg, expected_names=self.names)
        except ValueError as exc:  # AudioPacketError is a ValueError
            self._warn('bad audio packets', f'audio packet refused: {exc}')
            if 0 < msg.width <= MAX_PACKET_SAMPLES:
                # its stamp still tells where the stream is (so the next packet is no false gap)
                self.stream.check(stamp, msg.width)
            return
        if not self._check_timing(stamp, packet.frames.shape[1]):
            return
        problems = packet.problems()
        if packet.ignored_fields:
            self._warn('unknown channel names', 'audio packet: fields not in the array file: '
                       + ', '.join(packet.ignored_fields))
        if packet.missing_names:
            self.diag.count('packets missing microphones')
        bad = ~packet.usable
        if np.any(bad):
            self._warn('unusable channels', 'audio packet: channels left out: ' + '; '.join(
                p for p in problems if not p.startswith(('fields not', 'microphones missing'))))
        keep = np.flatnonzero(packet.usable)
        frames = packet.frames[keep]
        names = [packet.names[i] for i in keep]
        with self._cv:
            if len(self._queue) >= int(self.get_parameter('queue_size').value):
                self._queue.popleft()
                self._warn('queue drops', 'processing cannot keep up: oldest queued packet dropped')
            self._queue.append((stamp, frames, names, arrival, msg.header.stamp))
            self._cv.notify_all()

    def _check_timing(self, stamp, n_samples):
        """Check the packet's stamp against the stream (stream_health); False: refuse the packet."""
        event = self.stream.check(stamp, n_samples)
        if event.measured_rate is not None:
            self.diag.set_value('sample rate from stamps (Hz)', float(event.measured_rate))
        if event.kind == 'ok':
            return True
        self._warn(STREAM_COUNTERS[event.kind], event.message)
        if event.dropped:
            self.diag.count('packets missed (estimated)', event.dropped)
        return event.use

    def _on_reset(self, request, response):
        with self._state_lock:
            self.localizer.reset()
        self._last_evidence_stamp = -math.inf
        self.diag.count('resets')
        response.success = True
        response.message = 'evidence grid cleared'
        self.get_logger().info('evidence grid cleared on request')
        return response

    # ----------------------------------------------------------------- worker thread
    def _next_packet(self):
        """Block until a packet is queued and odometry covers its stamp (or ``odom_wait`` passed)."""
        with self._cv:
            while self._running and not self._queue:
                self._cv.wait(0.2)
            if not self._running:
                return None
            stamp, _, _, arrival, _ = self._queue[0]
            wait = float(self.get_parameter('odom_wait').value)
            deadline = arrival + wait
            while (self._running and self._last_odom_stamp < stamp and self.robot_mics
                   and time.monotonic() < deadline):
                self._cv.wait(min(0.05, max(1e-3, deadline - time.monotonic())))
            mic_wait = float(self.get_parameter('mic_wait').value)
            if self.count_publishers(self._progress_topic) > 0:
                # wait while the image stream is alive (progress within mic_wait): a stopped camera must
                # not hold the audio up
                def alive(now):  # before the first progress, the packet's own arrival starts the clock
                    since = arrival if self._mic_progress_wall == -math.inf else self._mic_progress_wall
                    return now - since < mic_wait

                while self._running:
                    now = time.monotonic()
                    self._apply_progress(now)  # a held promise may have timed out (then it is released)
                    if self._mic_progress >= stamp or not alive(now):
                        break
                    self._cv.wait(0.05)
                if self._mic_progress < stamp:
                    self.diag.count('packets ahead of the image stream')
            if not self._running:
                return None
            return self._queue.popleft()

    def _known_microphones(self, stamp):
        known = {}
        with self._cv:
            pose = self.poses.at(stamp)
        sigma_r = float(self.get_parameter('robot_mic_sigma').value)
        if pose is not None:
            for m in self.robot_mics:
                known[m.name] = KnownMicrophone(m.name, m.channel, pose.apply(m.position), sigma_r)
        timeout = float(self.get_parameter('mic_timeout').value)
        for name, (pos, sigma, channel) in self.wireless.at(stamp, timeout).items():
            known[name] = KnownMicrophone(name, channel, pos, sigma)
        return known, pose is not None

    def _work(self):
        while self._running:
            item = self._next_packet()
            if item is None:
                return
            try:
                self._process(*item)
                if (self._persist_path and time.monotonic() - self._last_save
                        >= float(self.get_parameter('persist_period').value)):
                    self._last_save = time.monotonic()
                    self._save_evidence()
            except Exception as exc:  # noqa: BLE001 - a bug must not kill the worker; say it loudly
                self.diag.count('processing errors')
                self.diag.report(ERROR, 'processing error', time.monotonic())
                self.get_logger().error(f'packet processing failed: {type(exc).__name__}: {exc}',
                                        throttle_duration_sec=5.0)

    def _process(self, stamp, frames, names, arrival, msg_stamp):
        start = time.monotonic()
        self.diag.latency('queue wait', start - arrival)
        known, have_pose = self._known_microphones(stamp)
        if not have_pose and self.robot_mics:
            self.diag.count('packets without odometry')
        self._check_geometry(names, known)
        with self._state_lock:
            result = self.localizer.process_packet(frames, names, stamp, known)
            clusters = list(result.clusters) if result.used else []
            evidence = None
            period = float(self.get_parameter('evidence_period').value)
            if result.used and stamp - self._last_evidence_stamp >= period:
                evidence = self.localizer.evidence.log_odds.copy()
                self._last_evidence_stamp = stamp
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
        header_stamp = msg_stamp  # exactly the packet's stamp (no float round trip)
        threshold = float(self.get_parameter('min_log_likelihood').value)
        if clusters and clusters[0].log_likelihood >= threshold:
            best = clusters[0]
            self.pub_source.publish(point_stamped(best.centroid, self.world_frame, header_stamp))
            self.diag.count('sources published')
            self.diag.set_value('best source', '[%.2f, %.2f, %.2f] L_c=%.1f'
                                % (*best.centroid, best.log_likelihood))
        n_max = int(self.get_parameter('max_sources').value)
        self.pub_sources.publish(sources_marker_array(clusters[:n_max], self.world_frame, header_stamp))
        if evidence is not None:
            self.pub_evidence.publish(self._evidence_cloud(evidence, header_stamp))
        self.diag.latency('packet to source (wall)', time.monotonic() - arrival)

    def _check_geometry(self, names, known):
        """
        Report what the microphones in use can resolve (array_geometry).

        Analysed when the set of microphones with known positions changes or one of them moved more than
        `GEOMETRY_MOVE` m since the last analysis; logged when the set or the verdict (rank, coincident
        pairs, microphones outside the grid) changes.
        """
        in_use = tuple(sorted(n for n in names if n in known))
        positions = np.array([known[n].position for n in in_use], dtype=float).reshape(-1, 3)
        last = self._geometry_set
        if (last is not None and last[0] == in_use
                and np.all(np.linalg.norm(positions - last[1], axis=1) <= GEOMETRY_MOVE)):
            return
        if len(in_use) < 2:
            verdict = (in_use,)
            text = (f'{len(in_use)} microphone{"" if len(in_use) == 1 else "s"} with known positions '
                    f'({", ".join(in_use) or "none"}): nothing is resolvable, packets are not used')
            warn = True
        else:
            try:
                report = analyze_geometry(positions, in_use, grid=self.config.grid,
                                          min_separation=self.localizer.min_separation)
            except ValueError as exc:
                self.get_logger().warning(f'microphone geometry not analysed: {exc}',
                                          throttle_duration_sec=5.0)
                return
            verdict = (in_use, report.rank, tuple(report.degenerate_pairs and
                                                  [(a, b) for a, b, _ in report.degenerate_pairs]),
                       tuple(report.outside_grid))
            text = report.summary()
            warn = bool(report.warnings)
            self.diag.set_value('geometry rank', report.rank)
        self._geometry_set = (in_use, positions)
        self.diag.set_value('geometry', text)
        if verdict == self._geometry_verdict:
            return
        self._geometry_verdict = verdict
        self.diag.count('geometry reports')
        if len(in_use) >= 2:
            if report.outside_grid:
                self.diag.count('microphones outside the grid', len(report.outside_grid))
            if report.degenerate_pairs:
                self.diag.count('coincident microphone pairs', len(report.degenerate_pairs))
        line = f'microphones in use: {", ".join(in_use) or "none"}: {text}'
        if warn:
            self.diag.count('geometry warnings')
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)

    def _evidence_cloud(self, log_odds, stamp):
        thr = float(self.get_parameter('evidence_threshold').value)
        keep = log_odds > (logit(thr) if 0.0 < thr < 1.0 else (-np.inf if thr <= 0.0 else np.inf))
        mode = self.get_parameter('evidence_intensity').value
        if mode == 'log_odds':
            value = log_odds[keep]
        elif mode == 'relative':
            peak = float(log_odds.max())
            value = np.clip(log_odds[keep] / peak, 0.0, 1.0) if peak > 0 else np.zeros(int(keep.sum()))
        else:
            value = sigmoid(log_odds[keep])
        return evidence_cloud(self._cell_centers(np.flatnonzero(keep)), value, self.world_frame, stamp)

    def _cell_centers(self, flat):
        """Centres (n, 3) m of the cells with flat indices ``flat`` (n,): only those, not the whole grid."""
        grid = self.config.grid
        ix, iy, iz = np.unravel_index(flat, grid.shape)
        return np.stack([grid.axis_centers(0)[ix], grid.axis_centers(1)[iy], grid.axis_centers(2)[iz]],
                        axis=1)

    def _publish_diagnostics(self):
        now = time.monotonic()
        with self._cv:
            self.diag.set_value('queue length', len(self._queue))
        self.diag.set_value('wireless microphones seen', ', '.join(self.wireless.names()) or 'none')
        self.diag.set_value('evidence updates', int(self.localizer.evidence.n_updates))
        # whether packets are held for the image stream: this node's own view of the graph, which may
        # lag another node's after a start-up
        self.diag.set_value('image progress publishers', self.count_publishers(self._progress_topic))
        status = self.diag.status(now)
        self.pub_diag.publish(diagnostic_array([status], self.get_clock().now().to_msg()))

    def destroy_node(self):
        """Stop the worker thread, then destroy the node."""
        with self._cv:
            self._running = False
            self._cv.notify_all()
        self._worker.join(timeout=5.0)
        self._save_evidence(final=True)
        return super().destroy_node()


def main(args=None):
    """Run the node (``ros2 run dynarray_ros source_localizer``; ROS arguments in ``args``/argv)."""
    return run_node('source_localizer', SourceLocalizerNode, args)


if __name__ == '__main__':
    sys.exit(main())
