# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Time, trust, memory and graph hygiene of the installed nodes, each failure case through separate processes.

One absurd stamp (odometry, audio, image) never stops a node and counters stay meaningful; a replay that
loops back re-anchors; an image stream behind the audio clock is waited for at most ``progress_timeout``
and a stall is reported; queues stay within their byte budgets; ``microphones`` markers cannot move robot
microphones; a huge marker array is refused unread; camera_info is keyed by content; a second node with
the same name is warned about.
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from conftest import call_service  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.image import pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.microphones import microphone_marker, microphones_marker_array  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns  # noqa: E402
from dynarray_ros.ros.simulated_sensors import ODOMETRY_POSE_VARIANCES  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

T0 = 3_000_000.0  # s: an old recording's stamps
FAR = 1e9         # s: an absurd stamp (years ahead)
RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
#: extraction after every packet: the tests tell the packets used by the stamps of their sources
EVERY_PACKET = {'extraction.period': 0.0}
SL, ML = 'source_localizer', 'mic_localizer'


class Status:
    """Latest /diagnostics status per node name: level, message, key/values."""

    def __init__(self, node):
        self.values, self.levels, self.messages = {}, {}, {}
        self.seen_messages = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._cb, 100)

    def _cb(self, msg):
        for s in msg.status:
            name = s.name.split(': ')[-1]
            self.values[name] = diagnostic_values(s)
            self.levels[name] = s.level[0] if isinstance(s.level, bytes) else int(s.level)
            self.messages[name] = s.message
            self.seen_messages.setdefault(name, []).append((self.levels[name], s.message))

    def count(self, name, key):
        return int(float(self.values.get(name, {}).get(key, 0)))


class Driver:
    """A test node publishing the fusion node's inputs for a standing robot, stamps from ``T0``."""

    def __init__(self, node, spin_until, world):
        self.node, self.spin_until, self.world = node, spin_until, world
        self.cfg = world.config
        self.T = self.cfg.packet_samples / self.cfg.sample_rate
        self.status = Status(node)
        self.sources = {}
        node.create_subscription(PointStamped, 'source', self._on_source, RELIABLE)
        self.pub_audio = node.create_publisher(PointCloud2, 'audio', RELIABLE)
        self.pub_odom = node.create_publisher(Odometry, 'odom', RELIABLE)
        self.pub_mics = node.create_publisher(MarkerArray, 'microphones', RELIABLE)
        self.frames = [world.render_audio(k * self.T, self.cfg.packet_samples) for k in range(4)]

    def _on_source(self, msg):
        self.sources[time_to_ns(msg.header.stamp)] = np.array([msg.point.x, msg.point.y, msg.point.z])

    def wait_ready(self, name=SL):
        assert self.spin_until(lambda: name in self.status.values
                               and self.pub_audio.get_subscription_count() > 0
                               and self.pub_mics.get_subscription_count() > 0, 40.0)

    def odom(self, t0, t1, step=0.05):
        for t in np.arange(t0, t1, step):
            self.pub_odom.publish(transform_to_odometry(self.world.base_transform(), 0.0, 0.0,
                                                        self.cfg.world_frame, self.cfg.base_frame, float(t),
                                                        ODOMETRY_POSE_VARIANCES))

    def wireless(self, stamp):
        located = [(w.name, w.channel, w.position, 0.01, stamp) for w in self.world.scenario.wireless]
        self.pub_mics.publish(microphones_marker_array(located, self.cfg.world_frame))

    def packet(self, stamp, k=0, frames=None):
        frames = self.frames[k % 4] if frames is None else frames
        self.pub_audio.publish(audio_to_pointcloud2(frames, self.world.channel_names, stamp,
                                                    self.cfg.base_frame))
        return time_to_ns(seconds_to_time(stamp))

    def inputs(self, t0, n):
        """Odometry and sightings covering ``n`` packets from ``t0``; returns the packet stamps."""
        self.odom(t0 - 0.5, t0 + n * self.T + 0.5)
        self.wireless(t0 - 0.05)
        self.spin_until(lambda: False, 0.3)
        return [t0 + k * self.T for k in range(n)]

    def used(self, ns_list, timeout=30.0):
        return self.spin_until(lambda: all(ns in self.sources for ns in ns_list), timeout)


def _rss_mib(pid):
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise AssertionError('no VmRSS')


@pytest.fixture
def driver(ros_node, world):
    node, spin_until = ros_node('time_trust_driver')
    return Driver(node, spin_until, world)


def test_one_far_future_odometry_and_audio_stamp_do_not_stop_the_fusion_and_a_loop_re_anchors(
        ros_process, driver):
    proc = ros_process(SL, params={**EVERY_PACKET, 'diagnostics_period': 0.2, 'warning_period': 0.0,
                                   'evidence_period': 0.0})
    d = driver
    d.wait_ready()
    stamps = d.inputs(T0, 10)
    assert d.used([d.packet(t, k) for k, t in enumerate(stamps[:3])]), d.status.values.get(SL)
    d.odom(FAR, FAR + 0.01)            # one odometry message years ahead
    d.packet(FAR)                      # one audio packet years ahead
    d.spin_until(lambda: False, 0.3)
    after = [d.packet(t, k) for k, t in enumerate(stamps[3:], 3)]
    assert d.used(after), (d.status.values.get(SL), proc.log()[-3000:])
    assert d.spin_until(lambda: d.status.count(SL, 'odometry time jumps') == 1
                        and d.status.count(SL, 'stamps ahead') == 1, 10.0), d.status.values.get(SL)
    v = d.status.values[SL]
    assert d.status.count(SL, 'packets missed (estimated)') == 0 and d.status.count(SL, 'audio gaps') == 0, v
    # a replay that loops back 100 s: odometry and audio re-anchor after time_confirm (3) messages each
    looped = d.inputs(T0 - 100.0, 8)
    sent = [d.packet(t, k) for k, t in enumerate(looped)]
    assert d.used(sent[2:]), (d.status.values.get(SL), proc.log()[-3000:])
    assert d.spin_until(lambda: d.status.count(SL, 'odometry re-anchors') == 1
                        and d.status.count(SL, 'stream resyncs') == 1, 10.0), d.status.values.get(SL)
    assert d.status.count(SL, 'packets missed (estimated)') == 0
    log = proc.log()
    assert 'odometry refused: odometry stamp' in log and 'a clock jump' in log and 're-anchored' in log
    assert proc.running()


def _progress(pub, stamp):
    pub.publish(Header(stamp=seconds_to_time(stamp), frame_id='odom'))


def test_an_image_stream_behind_the_audio_clock_is_a_stall_then_a_timeout_never_a_hold_for_good(
        ros_process, driver):
    proc = ros_process(SL, params={**EVERY_PACKET, 'diagnostics_period': 0.2, 'warning_period': 0.0,
                                   'evidence_period': 0.0,
                                   'progress_timeout': 4.0, 'stall_timeout': 1.5, 'mic_wait': 2.0})
    d = driver
    pub_progress = d.node.create_publisher(Header, 'microphones_progress', RELIABLE)
    d.wait_ready()
    assert d.spin_until(lambda: d.status.values.get(SL, {}).get('image progress publishers') == '1', 20.0)
    stamps = d.inputs(T0, 6)
    start = time.monotonic()
    clock = {'next': 0.0}

    def camera_behind():  # a live camera whose clock is 10 s behind the audio's
        now = time.monotonic()
        if now >= clock['next']:
            _progress(pub_progress, T0 - 10.0 + (now - start))
            clock['next'] = now + 0.1
        return False

    sent = [d.packet(t, k) for k, t in enumerate(stamps)]
    assert d.spin_until(lambda: camera_behind() or d.status.levels.get(SL) == 2
                        and 'stalled' in d.status.messages[SL], 10.0), d.status.messages.get(SL)
    msg = d.status.messages[SL]
    assert 'audio packets received but none used' in msg and 'waits for image progress' in msg
    assert not d.sources                       # held, and said so
    assert d.spin_until(lambda: camera_behind() or all(ns in d.sources for ns in sent), 20.0), \
        (d.status.values.get(SL), proc.log()[-3000:])
    assert time.monotonic() - start >= 3.5     # the first packet waited progress_timeout
    assert d.spin_until(lambda: camera_behind() or 'stalled' not in d.status.messages.get(SL, ''), 5.0), \
        (d.status.seen_messages[SL][-3:], d.status.values[SL])
    v = d.status.values[SL]
    assert d.status.count(SL, 'image progress timeouts') == 1 and v['stalls'] == '1', v
    assert float(v['audio ahead of image progress (s)']) > 5.0, v
    # later packets pass at once while the camera stays behind: no second timeout
    more = [d.packet(t, k) for k, t in enumerate(d.inputs(stamps[-1] + d.T, 4))]
    assert d.spin_until(lambda: camera_behind() or all(ns in d.sources for ns in more), 10.0)
    assert d.status.count(SL, 'image progress timeouts') == 1
    assert 'did not reach the packet stamp' in proc.log()


def test_audio_queue_stays_within_its_byte_budget_oversize_packets_refused_memory_given_back(
        ros_process, driver):
    budget_mib = 32
    proc = ros_process(SL, params={**EVERY_PACKET, 'diagnostics_period': 0.2, 'warning_period': 0.0,
                                   'queue_bytes': budget_mib << 20, 'max_packet_bytes': 8 << 20,
                                   'progress_timeout': 3600.0, 'mic_wait': 3.0, 'odom_wait': 0.2})
    d = driver
    pub_progress = d.node.create_publisher(Header, 'microphones_progress', RELIABLE)
    d.wait_ready()
    stamps = d.inputs(T0, 4)
    assert d.used([d.packet(t, k) for k, t in enumerate(stamps)])
    assert d.spin_until(lambda: d.status.values.get(SL, {}).get('image progress publishers') == '1', 20.0)
    base = _rss_mib(proc.pid)
    n_big = 1 << 18                    # samples: 4 channels x 4 bytes -> 4 MiB per packet
    big = np.random.default_rng(0).normal(scale=0.01, size=(4, n_big)).astype(np.float32)
    # stamped where no microphone position is known: the queue's memory is measured, not the localizer's
    # caches for 2**18-sample packets
    t_big = stamps[-1] + d.T + 2.5
    dur = n_big / d.cfg.sample_rate
    peak = base
    for k in range(30):                # 120 MiB while the images hold the queue (progress stays behind)
        _progress(pub_progress, stamps[0])
        d.packet(t_big + k * dur, frames=big)
        d.spin_until(lambda: False, 0.05)
        peak = max(peak, _rss_mib(proc.pid))
    huge = np.zeros((4, 1 << 20), dtype=np.float32)   # 16 MiB: above max_packet_bytes
    d.packet(t_big + 30 * dur, frames=huge)
    assert d.spin_until(lambda: _progress(pub_progress, stamps[0]) or
                        d.status.count(SL, 'bad audio packets') == 1, 20.0), d.status.values.get(SL)
    for _ in range(20):
        peak = max(peak, _rss_mib(proc.pid))
        d.spin_until(lambda: False, 0.1)
    v = d.status.values[SL]
    assert int(v['queue bytes']) <= budget_mib << 20 and d.status.count(SL, 'queue drops') >= 20, v
    # resident memory: the budget plus the packets in flight (decoding one takes two copies of it)
    assert peak - base < budget_mib + 96, (base, peak)
    # the camera stops: the held packets are processed, the queue empties, the memory is given back
    assert d.spin_until(lambda: d.status.values[SL]['queue length'] == '0', 120.0), d.status.values.get(SL)
    d.spin_until(lambda: False, 2.0)
    after = _rss_mib(proc.pid)
    print(f'source_localizer RSS: {base:.1f} MiB before, {peak:.1f} MiB peak, {after:.1f} MiB after')
    # what stays is the middleware's receive pool, which Fast DDS grows to the burst's samples and keeps
    # (30-63 MiB over the start measured across runs and loads): bounded by the budget plus that margin
    assert after - base < budget_mib + 48 and peak - after > 20, (base, peak, after)
    assert d.status.values[SL].get('memory releases') == '1'
    assert 'more than max_packet_bytes' in proc.log() and proc.running()


def test_markers_cannot_move_robot_microphones_and_a_huge_array_is_refused_unread(ros_process, driver, world):
    proc = ros_process(SL, params={**EVERY_PACKET, 'diagnostics_period': 0.2, 'warning_period': 0.0,
                                   'evidence_period': 0.0})
    d = driver
    d.wait_ready()
    stamps = d.inputs(T0, 12)
    robot = [m for m in d.cfg.microphones if m.mount == 'robot']
    wrong = [microphone_marker(m.name, m.channel, [4.0, -3.0, 0.2], 0.001, d.cfg.world_frame, T0 - 0.01)
             for m in robot]
    unset = Marker(ns='microphones', action=Marker.ADD, type=Marker.SPHERE)   # id 0, empty text
    unset.header.frame_id = d.cfg.world_frame
    unset.header.stamp = seconds_to_time(T0 - 0.01)
    unset.pose.position.x, unset.scale.x = 4.0, 0.003
    d.pub_mics.publish(MarkerArray(markers=wrong + [unset]))
    assert d.spin_until(lambda: d.status.count(SL, 'robot microphone markers') == len(robot)
                        and d.status.count(SL, 'unnamed microphone markers') == 1, 10.0), d.status.values
    sent = [d.packet(t, k) for k, t in enumerate(stamps[:8])]
    assert d.used(sent)
    truth = world.scenario.source.position
    error = np.linalg.norm(d.sources[sent[-1]] - truth)
    assert error < 0.6, (d.sources[sent[-1]], truth)
    # a 10 000-marker array: refused before it is deserialised, the executor goes on at once
    huge = MarkerArray(markers=[microphone_marker('wireless_a', 2, [0.0, 0.0, 1.0], 0.01, d.cfg.world_frame,
                                                  T0) for _ in range(10000)])
    assert len(serialize_message(huge)) > 256 * 1024
    d.pub_mics.publish(huge)
    client = d.node.create_client(Trigger, f'{SL}/reset')
    assert d.spin_until(lambda: d.status.count(SL, 'marker arrays capped') == 1, 20.0)
    start = time.monotonic()
    assert call_service(client, Trigger.Request(), d.spin_until).success
    assert time.monotonic() - start < 1.0      # the executor was not blocked by the array
    later = [d.packet(t, k) for k, t in enumerate(stamps[8:])]
    assert d.used(later)
    assert 'refused unread' in proc.log() and 'robot-mounted microphone' in proc.log()


# --------------------------------------------------------------------------------------- mic_localizer
class Camera:
    """A test node publishing images, camera_info and odometry to a mic_localizer."""

    def __init__(self, node, spin_until, world):
        self.node, self.spin_until, self.world = node, spin_until, world
        self.status = Status(node)
        self.arrays = []
        node.create_subscription(MarkerArray, 'microphones', self.arrays.append, RELIABLE)
        self.pub_img = node.create_publisher(Image, 'image_raw', RELIABLE)
        self.pub_info = node.create_publisher(CameraInfo, 'camera_info', RELIABLE)
        self.pub_odom = node.create_publisher(Odometry, 'odom', RELIABLE)
        cfg = world.config
        self.odom = lambda t: self.pub_odom.publish(transform_to_odometry(
            world.base_transform(), 0.0, 0.0, cfg.world_frame, cfg.base_frame, float(t),
            ODOMETRY_POSE_VARIANCES))
        assert spin_until(lambda: ML in self.status.values and self.pub_img.get_subscription_count() > 0
                          and self.pub_info.get_subscription_count() > 0, 40.0)

    def image(self, stamp):
        return pixels_to_image(self.world.render_image().gray, 'mono8', self.world.config.camera.frame, stamp)

    def seen(self, stamp):
        ns = time_to_ns(seconds_to_time(stamp))
        return {m.text for a in self.arrays for m in a.markers
                if m.action == Marker.ADD and time_to_ns(m.header.stamp) == ns}


def test_mic_localizer_survives_time_jumps_oversize_images_and_keys_camera_info_by_content(
        ros_process, ros_node, world):
    proc = ros_process(ML, params={'diagnostics_period': 0.2, 'warning_period': 0.0, 'odom_wait': 5.0,
                                   'max_image_lag': 0.0, 'image_qos': 'reliable'})
    node, spin_until = ros_node('camera_driver')
    c = Camera(node, spin_until, world)
    base = _rss_mib(proc.pid)
    # 8000 x 8000 images before any camera_info: refused before they are held
    giant = Image(height=8000, width=8000, encoding='mono8', step=8000, data=bytes(8000 * 8000))
    giant.header.frame_id = world.config.camera.frame
    rss = []
    for k in range(12):
        giant.header.stamp = seconds_to_time(T0 + 0.1 * k)
        c.pub_img.publish(giant)
        assert spin_until(lambda: c.status.count(ML, 'oversize images') == k + 1, 60.0), c.status.values
        spin_until(lambda: False, 0.5)
        rss.append(_rss_mib(proc.pid))
    print(f'mic_localizer RSS: {base:.1f} MiB before, after each 64 MB image: {[round(r) for r in rss]}')
    # bounded: what the middleware keeps to receive the largest message does not grow with their number
    assert rss[-1] - base < 200 and rss[-1] - rss[3] < 32, (base, rss)
    for t in np.arange(T0, T0 + 10.0, 0.05):
        c.odom(t)
    c.odom(FAR)                                  # one odometry message years ahead
    for t in np.arange(T0 + 10.0, T0 + 12.0, 0.05):
        c.odom(t)
    # a camera_info always stamped 0 whose first copy has K = 0, then valid ones with the same stamp
    zero = camera_to_camera_info(world.camera, 0.0)
    zero.k = [0.0] * 9
    c.pub_info.publish(zero)
    assert spin_until(lambda: c.status.count(ML, 'bad camera_info') == 1, 20.0)
    for _ in range(2):
        c.pub_info.publish(camera_to_camera_info(world.camera, 0.0))
    spin_until(lambda: False, 0.5)
    c.pub_img.publish(c.image(T0 + 1.0))
    assert spin_until(lambda: c.seen(T0 + 1.0) == {'wireless_a', 'wireless_b'}, 30.0), c.status.values.get(ML)
    # same-stamp images with other content are taken and counted; an exact copy is dropped and counted
    img = c.image(T0 + 2.0)
    c.pub_img.publish(img)
    c.pub_img.publish(img)
    c.pub_img.publish(c.image(T0 + 2.0))
    c.pub_img.publish(c.image(T0 + 2.0))
    assert spin_until(lambda: c.status.count(ML, 'images with a repeated stamp') == 2
                      and c.status.count(ML, 'images duplicated') == 1, 30.0), c.status.values.get(ML)
    c.pub_img.publish(c.image(T0 + 3.0))
    assert spin_until(lambda: c.seen(T0 + 3.0) == {'wireless_a', 'wireless_b'}, 30.0)
    assert c.status.count(ML, 'odometry time jumps') == 1
    assert c.status.count(ML, 'images without odometry') == 0
    log = proc.log()
    assert 'more than max_image_bytes' in log and 'is a copy of one taken' in log
    assert proc.running()


def test_a_second_node_with_the_same_name_is_warned_about(ros_process, ros_node):
    first = ros_process(ML, params={'diagnostics_period': 0.3})
    node, spin_until = ros_node('name_watcher')
    status = Status(node)
    assert spin_until(lambda: status.values.get(ML, {}).get('nodes with this name') == '1', 40.0)
    second = ros_process(ML, params={'diagnostics_period': 0.3})
    assert spin_until(lambda: status.count(ML, 'duplicate node name') >= 1
                      and status.values[ML].get('nodes with this name') == '2', 40.0), status.values.get(ML)
    assert spin_until(lambda: 'duplicate node name' in status.messages.get(ML, ''), 10.0)
    # both say so (each in its own time: the graph reaches the second node later)
    phrase = '2 nodes named /mic_localizer are in the graph'
    assert spin_until(lambda: all(phrase in p.log() for p in (first, second)), 30.0)


def test_sigint_and_sigterm_under_load_exit_0_without_a_traceback_several_times(ros_process, ros_node):
    import os
    import signal
    # the simulator keeps running (the tour, then standing) and loads both nodes with audio and images
    ros_process('simulator', params={'rate_factor': 2.0, 'wait_for_subscribers': 0.0, 'max_duration': 0.0})
    node, spin_until = ros_node('signal_watcher')
    status = Status(node)
    for round_, sig in enumerate((signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGTERM)):
        status.values.pop(SL, None)
        status.values.pop(ML, None)
        procs = [ros_process(SL, params={'diagnostics_period': 0.3}),
                 ros_process(ML, params={'diagnostics_period': 0.3})]
        # the new processes' own start-up lines (logged after rclpy.init has installed its signal
        # handlers), then their own counters: a late /diagnostics of the previous round's processes
        # must not let the signal reach a process still starting
        assert spin_until(lambda: all('array ' in p.log() for p in procs), 60.0), \
            (round_, [p.log() for p in procs])
        status.values.pop(SL, None)
        status.values.pop(ML, None)
        assert spin_until(lambda: status.count(SL, 'audio packets received') >= 5
                          and status.count(ML, 'images received') >= 2, 60.0), (round_, status.values)
        for p in procs:
            os.killpg(p.pid, sig)
        for p in procs:
            code = p.wait(20.0)
            log = p.log()
            assert code == 0, (round_, sig, p.name, log[-2000:])
            for bad in ('Traceback', 'processing failed', 'Failed to publish', 'context is invalid'):
                assert bad not in log, (round_, sig, p.name, log[-2000:])
