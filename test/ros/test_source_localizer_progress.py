# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``microphones_progress`` / ``microphones`` ordering race, reproduced deterministically.

The fusion node (installed ``source_localizer``, no odometry: only the two wireless microphones can be
known) gets an image's progress *before* the MarkerArray that image produced, as two topics may deliver
them. The packet between that image and the next one must still be used with those microphones; a
promise that is never kept holds the packet for at most ``mic_wait`` and is counted.
"""

from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from dynarray_ros.core.array_config import load_array_config  # noqa: E402
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.microphones import microphones_marker_array  # noqa: E402
from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns  # noqa: E402
from dynarray_ros.ros.codecs.progress import progress_header, promises_microphones  # noqa: E402
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,  # noqa: E402
                                                         SimulatedWorld)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
T0 = 3_000_000.0  # s: stamps of an old recording
SL = 'source_localizer'


def test_progress_header_promise_round_trip():
    assert promises_microphones(progress_header(seconds_to_time(1.5), 'odom', True))
    plain = progress_header(seconds_to_time(1.5), 'odom', False)
    assert plain.frame_id == 'odom' and not promises_microphones(plain)
    assert not promises_microphones(Header(frame_id=''))  # a publisher that knows nothing of promises


@pytest.fixture(scope='module')
def world():
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    sc = load_scenario(default_scenario_file(), cfg)
    w = SimulatedWorld(sc, cfg, run_tour=False)
    stop = sc.tour[0]
    w.robot.x, w.robot.y, w.robot.yaw = float(stop.position[0]), float(stop.position[1]), float(stop.yaw)
    return w, cfg


class Driver:
    def __init__(self, ros_process, ros_node, world, mic_wait):
        self.w, self.cfg = world
        self.T = self.cfg.packet_samples / self.cfg.sample_rate
        self.fusion = ros_process(SL, {'odom_wait': 0.0, 'mic_wait': mic_wait, 'diagnostics_period': 0.2,
                                       'warning_period': 0.0, 'evidence_period': 100.0,
                                       'extraction.period': 0.0})  # a source per packet used
        self.node, self.spin_until = ros_node('progress_race_driver')
        self.diag = {}
        self.estimates = set()
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.node.create_subscription(PointStamped, 'source', lambda m: self.estimates.add(
            time_to_ns(m.header.stamp)), RELIABLE)
        self.pub_audio = self.node.create_publisher(PointCloud2, 'audio', RELIABLE)
        self.pub_mics = self.node.create_publisher(MarkerArray, 'microphones', RELIABLE)
        self.pub_progress = self.node.create_publisher(Header, 'microphones_progress', RELIABLE)
        assert self.spin_until(lambda: SL in self.diag and all(
            p.get_subscription_count() > 0 for p in (self.pub_audio, self.pub_mics, self.pub_progress))
            and self.node.count_publishers('microphones_progress') >= 1, 40.0), self.fusion.log()
        # the fusion node's own graph view must show the progress publisher too (it lags the driver's on
        # a loaded machine, and until then packets are not held for the image stream)
        assert self.spin_until(lambda: self.count('image progress publishers') >= 1, 40.0), self.diag.get(SL)

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.name.split(': ')[-1]] = diagnostic_values(s)

    def count(self, key):
        return int(float(self.diag.get(SL, {}).get(key, 0)))

    def progress(self, t, promised):
        self.pub_progress.publish(progress_header(seconds_to_time(t), self.cfg.world_frame, promised))

    def microphones(self, t):
        located = [(m.name, m.channel, m.position, 0.01, t) for m in self.w.scenario.wireless]
        self.pub_mics.publish(microphones_marker_array(located, self.cfg.world_frame))

    def packet(self, t):
        frames = self.w.render_audio(0.0, self.cfg.packet_samples)
        self.pub_audio.publish(audio_to_pointcloud2(frames, self.w.channel_names, t,
                                                    self.cfg.base_frame))

    def settle(self, seconds):
        self.spin_until(lambda: False, seconds)


def test_progress_before_its_microphones_waits_for_them(ros_process, ros_node, world):
    d = Driver(ros_process, ros_node, world, mic_wait=20.0)
    t = T0
    # the image at t located both wireless microphones; the next image (t + 0.4) saw nothing. Their
    # progress overtakes the image's MarkerArray and reaches the fusion node first ...
    d.progress(t, promised=True)
    d.progress(t + 0.4, promised=False)
    d.settle(0.5)
    # ... then a packet between the two images comes; without the promise it would be processed now,
    # with no microphone known at its stamp
    d.packet(t + 0.2)
    d.settle(1.5)
    assert d.count('packets used') + d.count('packets not used') == 0, sorted(d.diag[SL].items())
    # the MarkerArray arrives late: the packet goes on with the microphones of the image at t
    d.microphones(t)
    ns = time_to_ns(seconds_to_time(t + 0.2))
    assert d.spin_until(lambda: d.count('packets used') == 1 and ns in d.estimates, 20.0), \
        (sorted(d.diag[SL].items()), d.fusion.log())
    assert d.count('packets not used') == 0
    assert d.count('promised microphones missing') == 0
    assert d.count('packets ahead of the image stream') == 0
    assert d.fusion.running()


def test_promise_never_kept_holds_at_most_mic_wait_and_is_counted(ros_process, ros_node, world):
    d = Driver(ros_process, ros_node, world, mic_wait=1.5)
    t = T0 + 100.0
    d.microphones(t - 0.3)  # an earlier sighting, kept (and used) as the latest one
    d.progress(t - 0.3, promised=True)
    d.progress(t, promised=True)  # this image's MarkerArray is lost
    d.packet(t + 0.1)
    d.progress(t + 0.4, promised=False)
    assert d.spin_until(lambda: d.count('promised microphones missing') == 1
                        and d.count('packets used') == 1, 20.0), (sorted(d.diag[SL].items()), d.fusion.log())
    assert 'promised microphones that did not arrive' in d.fusion.log()
    assert d.fusion.running()
