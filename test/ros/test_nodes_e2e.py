# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
End to end over topics: the installed simulator, mic_localizer and source_localizer as separate processes.

1. Live: the simulated robot drives its 4-location tour at real time; the published ``source`` must end
   within 0.25 m of ``ground_truth/source``. The test also records what the simulator published and checks
   the topic contract (stamps taken from the inputs, marker layout, evidence cloud fields, no packet lost).
2. Replay: that recording (old stamps) is played at 5x real time into a fresh mic_localizer and
   source_localizer in another namespace, running on ``use_sim_time`` with the replay publishing
   ``/clock`` from the recorded stamps; the result must again be within 0.25 m, every packet processed.
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from conftest import INSTALL_CONFIG  # noqa: E402
from dynarray_ros.ros.codecs.audio import names_of  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.evidence_grid import cloud_fields  # noqa: E402
from dynarray_ros.ros.codecs.stamps import time_to_ns  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TOLERANCE = 0.25  # m, 3D
RECORDED = (('audio', PointCloud2), ('odom', Odometry), ('image_raw', Image), ('camera_info', CameraInfo))
_recording = {}  # the live run's recording, reused by the replay test


def _ns(t):
    return time_to_ns(t)


class Observer:
    """Subscribes to every topic of the contract under ``prefix``; records the simulator's outputs."""

    def __init__(self, node, prefix='', record=False):
        self.node = node
        self.record = [] if record else None
        self.stamps = {name: set() for name, _ in RECORDED}
        self.sources, self.truth, self.truth_mics = [], None, {}
        self.mic_markers, self.sources_msgs, self.evidence = [], [], None
        self.diag = {}
        self.tour_done = False
        reliable = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        for name, typ in RECORDED:
            node.create_subscription(typ, prefix + name, self._recorder(name), reliable)
        node.create_subscription(PointStamped, prefix + 'source', self.sources.append, reliable)
        node.create_subscription(PointStamped, prefix + 'ground_truth/source', self._on_truth, latched)
        node.create_subscription(MarkerArray, prefix + 'ground_truth/microphones', self._on_truth_mics,
                                 latched)
        node.create_subscription(MarkerArray, prefix + 'microphones', self.mic_markers.append, reliable)
        node.create_subscription(MarkerArray, prefix + 'sources', self.sources_msgs.append, reliable)
        node.create_subscription(PointCloud2, prefix + 'evidence_grid', self._on_evidence, latched)
        node.create_subscription(Bool, prefix + 'simulator/tour_done', self._on_done, latched)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _recorder(self, name):
        def cb(msg):
            self.stamps[name].add(_ns(msg.header.stamp))
            if self.record is not None:
                self.record.append((time.monotonic(), name, msg))
        return cb

    def _on_truth(self, msg):
        self.truth = np.array([msg.point.x, msg.point.y, msg.point.z])

    def _on_truth_mics(self, msg):
        for m in msg.markers:
            self.truth_mics[m.text] = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])

    def _on_evidence(self, msg):
        self.evidence = msg

    def _on_done(self, msg):
        self.tour_done = self.tour_done or msg.data

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.name] = diagnostic_values(s)

    def values(self, node_name):
        """Latest diagnostics key/values of the node whose status name ends with ``node_name``."""
        for name, values in self.diag.items():
            if name.endswith(': ' + node_name):
                return values
        return None

    def drained(self, node_name, n_packets):
        """The fusion node has received and finished every one of ``n_packets`` packets."""
        v = self.values(node_name)
        if v is None:
            return False
        done = int(v.get('packets used', 0)) + int(v.get('packets not used', 0))
        return (int(v.get('audio packets received', 0)) == n_packets and done == n_packets
                and v.get('queue length') == '0')

    def final_source(self):
        """The estimate with the latest stamp, (3,) m."""
        last = max(self.sources, key=lambda m: _ns(m.header.stamp))
        return np.array([last.point.x, last.point.y, last.point.z])


def _wait_for_nodes(obs, spin_until, names, timeout=40.0):
    assert spin_until(lambda: all(obs.values(n) is not None for n in names), timeout), \
        f'nodes did not come up (diagnostics seen from: {sorted(obs.diag)})'


def _check_contract(obs, world_frame='odom'):
    audio = obs.stamps['audio']
    images = obs.stamps['image_raw']
    # every estimate is stamped with the audio packet it came from, in the world frame
    assert obs.sources and all(_ns(m.header.stamp) in audio for m in obs.sources)
    assert all(m.header.frame_id == world_frame for m in obs.sources)
    # microphones: one sphere per microphone, id = channel, text = name, stamp = the image it was seen in
    adds = [m for a in obs.mic_markers for m in a.markers if m.action == Marker.ADD]
    assert {m.text for m in adds} == {'wireless_a', 'wireless_b'}
    assert all(m.ns == 'microphones' and m.type == Marker.SPHERE and m.header.frame_id == world_frame
               for m in adds)
    assert {(m.text, m.id) for m in adds} == {('wireless_a', 2), ('wireless_b', 3)}
    assert all(_ns(m.header.stamp) in images for m in adds)
    for name in ('wireless_a', 'wireless_b'):
        last = [m for m in adds if m.text == name][-1]
        p = np.array([last.pose.position.x, last.pose.position.y, last.pose.position.z])
        err = np.linalg.norm(p - obs.truth_mics[name])
        assert err < 0.08, f'{name} located {err:.3f} m from where the simulator put it'
        # scale is 3 sigma per axis: a located microphone is known to a few cm, not metres
        assert 0.0 < last.scale.x < 0.5 and 0.0 < last.scale.y < 0.5 and 0.0 < last.scale.z < 0.5
    # sources: DELETEALL first, then a sphere and an L_c text per cluster
    last = obs.sources_msgs[-1].markers
    assert last[0].action == Marker.DELETEALL
    assert last[1].type == Marker.SPHERE and last[2].text.startswith('L=')
    # evidence grid cloud: x, y, z, intensity of the cells above the display threshold
    cloud = obs.evidence
    assert cloud is not None and names_of(cloud) == ['x', 'y', 'z', 'intensity']
    pts = cloud_fields(cloud, ('x', 'y', 'z', 'intensity'))
    assert len(pts) > 0 and np.all((pts[:, 3] > 0.6) & (pts[:, 3] <= 1.0))


def test_live_tour_localizes_the_source(ros_process, ros_node):
    node, spin_until = ros_node('e2e_live_observer')
    obs = Observer(node, record=True)
    # the replay's processing (every image, every packet) on the live clock: the replay test below feeds
    # the same messages and must reach the same answer
    every_input = ('--ros-args', '--params-file', str(INSTALL_CONFIG / 'replay.yaml'))
    ros_process('mic_localizer', params={'use_sim_time': False}, args=every_input)
    ros_process('source_localizer', params={'evidence_period': 2.0, 'use_sim_time': False}, args=every_input)
    _wait_for_nodes(obs, spin_until, ('mic_localizer', 'source_localizer'))
    t0 = time.monotonic()
    # audio, image_raw, camera_info and odom have at least two subscribers each: this observer and a node
    sim = ros_process('simulator', params={'stop_after_tour': True, 'end_delay': 1.0,
                                           'wait_for_subscribers': 30.0, 'min_subscribers': 2})
    assert spin_until(lambda: not sim.running(), 150.0), 'the simulator did not finish its tour'
    tour_s = time.monotonic() - t0
    assert sim.wait(5.0) == 0, sim.log()
    n_audio = len(obs.stamps['audio'])
    assert spin_until(lambda: obs.drained('source_localizer', n_audio), 30.0), obs.values('source_localizer')
    spin_until(lambda: False, 0.5)
    assert obs.tour_done and obs.truth is not None
    est = obs.final_source()
    err = float(np.linalg.norm(est - obs.truth))
    print(f'live: {n_audio} packets over {tour_s:.1f} s, {len(obs.sources)} estimates, final {est.round(3)} '
          f'truth {obs.truth} error {err:.3f} m')
    print('live diagnostics:', obs.values('source_localizer'), obs.values('mic_localizer'))
    assert err <= TOLERANCE
    _check_contract(obs)
    v = obs.values('source_localizer')
    assert int(v['packets used']) > 0.8 * n_audio  # the robot microphones are always known from odometry
    _recording.update(messages=obs.record, truth=obs.truth, estimate=est, truth_mics=obs.truth_mics)


def _record_simulator(ros_process, ros_node):
    """Record the simulator alone (used when the replay test runs without the live test)."""
    node, spin_until = ros_node('e2e_recorder')
    obs = Observer(node, record=True)
    sim = ros_process('simulator', params={'stop_after_tour': True, 'end_delay': 1.0, 'rate_factor': 2.0,
                                           'wait_for_subscribers': 20.0})
    assert spin_until(lambda: not sim.running(), 150.0)
    spin_until(lambda: False, 0.5)
    _recording.update(messages=obs.record, truth=obs.truth, estimate=None, truth_mics=obs.truth_mics)


def test_replay_at_five_times_real_time(ros_process, ros_node):
    if not _recording:
        _record_simulator(ros_process, ros_node)
    messages = _recording['messages']
    assert messages
    # config/replay.yaml: every image and packet processed, on the recording's /clock
    args = ('--ros-args', '-r', '__ns:=/replay', '--params-file', str(INSTALL_CONFIG / 'replay.yaml'))
    ros_process('mic_localizer', args=args)
    ros_process('source_localizer', params={'evidence_period': 2.0}, args=args)
    node, spin_until = ros_node('e2e_replayer')
    obs = Observer(node, prefix='/replay/')
    pubs = {name: node.create_publisher(typ, '/replay/' + name, QoSProfile(
        depth=500, reliability=ReliabilityPolicy.RELIABLE)) for name, typ in RECORDED}
    clock = node.create_publisher(Clock, '/clock', 10)
    clock.publish(Clock(clock=messages[0][2].header.stamp))
    _wait_for_nodes(obs, spin_until, ('mic_localizer', 'source_localizer'))
    assert spin_until(lambda: all(p.get_subscription_count() >= 2 for p in pubs.values()), 20.0)
    # the fusion node holds packets for the image stream once its own graph view shows the progress
    # publisher (which may lag the player's view on a loaded machine)
    assert spin_until(lambda: int(float(obs.values('source_localizer').get('image progress publishers', 0)))
                      >= 1, 20.0), obs.values('source_localizer')
    spin_until(lambda: False, 1.0)
    # play in the recorded order with the recorded spacing divided by 5 (stamps untouched: an old recording)
    rate = 5.0
    first = messages[0][0]
    start = time.monotonic()
    now_ns = 0
    # as a camera driver does: each image's camera_info goes out just before it (the recorded arrival
    # order of the two topics is not guaranteed)
    infos = {_ns(m.header.stamp): m for _, n, m in messages if n == 'camera_info'}
    for arrival, name, msg in messages:
        if name == 'camera_info':
            continue
        due = start + (arrival - first) / rate
        spin_until(lambda: time.monotonic() >= due, max(0.0, due - time.monotonic()) + 0.01)
        if _ns(msg.header.stamp) > now_ns:  # the recording's clock, as a bag player with --clock
            now_ns = _ns(msg.header.stamp)
            clock.publish(Clock(clock=msg.header.stamp))
        if name == 'image_raw' and _ns(msg.header.stamp) in infos:
            pubs['camera_info'].publish(infos[_ns(msg.header.stamp)])
        pubs[name].publish(msg)
    play_s = time.monotonic() - start
    n_audio = sum(1 for _, name, _ in messages if name == 'audio')
    assert spin_until(lambda: obs.drained('source_localizer', n_audio), 60.0), obs.values('source_localizer')
    spin_until(lambda: False, 0.5)
    assert obs.sources, 'no source estimate from the replay'
    est = obs.final_source()
    truth = _recording['truth']
    err = float(np.linalg.norm(est - truth))
    span = (messages[-1][0] - first)
    print(f'replay: {n_audio} packets of a {span:.1f} s recording played in {play_s:.1f} s '
          f'({span / play_s:.1f}x), final {est.round(3)} error {err:.3f} m')
    print('replay diagnostics:', obs.values('source_localizer'), obs.values('mic_localizer'))
    assert err <= TOLERANCE
    assert span / play_s > 0.6 * rate
    # stamps come from the recording, not from the replay's clock
    assert all(_ns(m.header.stamp) in {_ns(x.header.stamp) for _, n, x in messages if n == 'audio'}
               for m in obs.sources)
    if _recording.get('estimate') is not None:
        # same inputs, same stamps: the same answer as live, whatever the speed
        assert np.linalg.norm(est - _recording['estimate']) < 0.03
