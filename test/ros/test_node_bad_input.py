# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Bad messages into the installed nodes: each gives a warning and a diagnostics count, and the node carries on.

Every test sends good data, then the bad messages, then good data again, and checks that the good data
before and after was used (estimates / located microphones stamped with the good messages' stamps).
"""

import time

import numpy as np
import pytest

pytest.importorskip('rclpy')

from conftest import call_service  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.image import pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.microphones import microphones_marker_array  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.stamps import (  # noqa: E402
    ns_to_time, seconds_to_time, time_to_ns, time_to_seconds)
from dynarray_ros.ros.simulated_sensors import ODOMETRY_POSE_VARIANCES  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

T0 = 1_000_000.0  # s: an old recording's stamps, far from the wall clock
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)


class Diag:
    """Latest /diagnostics key/values per node name."""

    def __init__(self, node):
        self.values = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._cb, 50)

    def _cb(self, msg):
        for s in msg.status:
            self.values[s.name.split(': ')[-1]] = diagnostic_values(s)

    def count(self, node_name, key):
        return int(self.values.get(node_name, {}).get(key, 0))


def _publish_odom(pub, world, stamps):
    cfg = world.config
    for t in stamps:
        pub.publish(transform_to_odometry(world.base_transform(), 0.0, 0.0, cfg.world_frame, cfg.base_frame,
                                          t, ODOMETRY_POSE_VARIANCES))


def test_source_localizer_survives_bad_audio(ros_process, ros_node, world):
    # a source per packet used: the packets used are told by their stamps
    proc = ros_process('source_localizer', params={'evidence_period': 0.0, 'extraction.period': 0.0})
    node, spin_until = ros_node('bad_audio_sender')
    diag = Diag(node)
    estimates = []
    node.create_subscription(PointStamped, 'source', estimates.append, RELIABLE)
    pub_audio = node.create_publisher(PointCloud2, 'audio', RELIABLE)
    pub_odom = node.create_publisher(Odometry, 'odom', RELIABLE)
    pub_mics = node.create_publisher(MarkerArray, 'microphones', RELIABLE)
    assert spin_until(lambda: 'source_localizer' in diag.values and pub_audio.get_subscription_count() > 0
                      and pub_mics.get_subscription_count() > 0, 30.0)
    cfg = world.config
    T = cfg.packet_samples / cfg.sample_rate
    n_packets = 16
    _publish_odom(pub_odom, world, T0 + np.arange(-1.0, n_packets * T + 1.0, 0.05))
    located = [(w.name, w.channel, w.position, 0.01, T0 + 0.5) for w in world.scenario.wireless]
    pub_mics.publish(microphones_marker_array(located, cfg.world_frame))
    spin_until(lambda: False, 0.3)
    names = world.channel_names
    sent = []

    def send(k, frames, channel_names):
        stamp = T0 + k * T
        pub_audio.publish(audio_to_pointcloud2(frames, channel_names, stamp, cfg.base_frame))
        sent.append(time_to_ns(seconds_to_time(stamp)))

    good = [world.render_audio(k * T, cfg.packet_samples) for k in range(n_packets)]
    for k in range(5):
        send(k, good[k], names)
    # wrong names: two fields renamed (the other two are still used)
    send(5, good[5], ['mic_x' if n == 'robot_left' else 'mic_y' if n == 'wireless_a' else n for n in names])
    # no field is a microphone of the array: the packet is refused
    send(6, good[6], ['a', 'b', 'c', 'd'])
    # wrong count: a single channel (too few microphones for a pair)
    send(7, good[7][:1], names[:1])
    # NaN samples on one channel: left out, the other three used
    nan = good[8].copy()
    nan[2, 100:120] = np.nan
    send(8, nan, names)
    # int16 instead of FLOAT32 fields: refused
    bad = audio_to_pointcloud2(good[9], names, T0 + 9 * T, cfg.base_frame)
    for f in bad.fields:
        f.datatype = 4
    pub_audio.publish(bad)
    sent.append(None)
    for k in range(10, n_packets):
        send(k, good[k], names)
    good_stamps = {sent[k] for k in list(range(5)) + list(range(10, n_packets))}

    def done():
        return diag.count('source_localizer', 'audio packets received') == len(sent) and \
            diag.values['source_localizer'].get('queue length') == '0' and \
            sent[-1] in {time_to_ns(m.header.stamp) for m in estimates}

    assert spin_until(done, 60.0), diag.values.get('source_localizer')
    v = diag.values['source_localizer']
    assert diag.count('source_localizer', 'unknown channel names') == 1, v
    assert diag.count('source_localizer', 'bad audio packets') == 2, v
    assert diag.count('source_localizer', 'packets missing microphones') >= 2, v
    assert diag.count('source_localizer', 'unusable channels') == 1, v
    stamps = {time_to_ns(m.header.stamp) for m in estimates}
    # good data before and after the bad packets was used
    assert good_stamps <= stamps
    # the renamed packet still had two known microphones and the NaN packet three: both used
    assert sent[5] in stamps and sent[8] in stamps and sent[7] not in stamps
    log = proc.log()
    for phrase in ('fields not in the array file', 'audio packet refused', 'channels left out',
                   'NaN/Inf samples'):
        assert phrase in log, f'no warning mentioning {phrase!r}'
    # ~/reset clears the evidence: the next packet starts a fresh grid (one update)
    client = node.create_client(Trigger, 'source_localizer/reset')
    assert call_service(client, Trigger.Request(), spin_until).success
    # a stamp that float seconds cannot hold exactly: the estimate must carry it to the nanosecond
    odd = ns_to_time(int(round((T0 + n_packets * T) * 1e9)) + 37)
    pub_audio.publish(audio_to_pointcloud2(world.render_audio(n_packets * T, cfg.packet_samples), names,
                                           odd, cfg.base_frame))
    _publish_odom(pub_odom, world, T0 + n_packets * T + np.arange(0.0, 1.0, 0.05))
    v = diag.values['source_localizer']
    assert spin_until(lambda: diag.values['source_localizer'].get('evidence updates') == '1'
                      and diag.count('source_localizer', 'resets') == 1, 20.0), v
    assert spin_until(lambda: time_to_ns(odd) in {time_to_ns(m.header.stamp) for m in estimates},
                      10.0)
    assert proc.running()


def _image(world, stamp, encoding='mono8'):
    res = world.render_image()
    return pixels_to_image(res.gray, encoding, world.config.camera.frame, stamp)


def test_mic_localizer_survives_bad_images_and_missing_camera_info(ros_process, ros_node, world):
    proc = ros_process('mic_localizer')
    node, spin_until = ros_node('bad_image_sender')
    diag = Diag(node)
    arrays = []
    node.create_subscription(MarkerArray, 'microphones', arrays.append, RELIABLE)
    pub_img = node.create_publisher(Image, 'image_raw', RELIABLE)
    pub_info = node.create_publisher(CameraInfo, 'camera_info', RELIABLE)
    pub_odom = node.create_publisher(Odometry, 'odom', RELIABLE)
    assert spin_until(lambda: 'mic_localizer' in diag.values and pub_img.get_subscription_count() > 0
                      and pub_info.get_subscription_count() > 0, 30.0)
    _publish_odom(pub_odom, world, T0 + np.arange(0.0, 10.0, 0.05))
    spin_until(lambda: False, 0.3)

    def seen(stamp):
        ns = time_to_ns(seconds_to_time(stamp))
        return {m.text for a in arrays for m in a.markers
                if m.action == Marker.ADD and time_to_ns(m.header.stamp) == ns}

    # an image before any camera_info: counted, held until the camera_info comes
    pub_img.publish(_image(world, T0 + 1.0))
    assert spin_until(lambda: diag.count('mic_localizer', 'images without camera_info') == 1, 20.0)
    info = camera_to_camera_info(world.camera, T0 + 1.0)
    pub_info.publish(info)
    assert spin_until(lambda: seen(T0 + 1.0) == {'wireless_a', 'wireless_b'}, 20.0)
    pub_img.publish(_image(world, T0 + 2.0))
    assert spin_until(lambda: seen(T0 + 2.0) == {'wireless_a', 'wireless_b'}, 20.0)
    # unknown encoding, truncated data, an all-zero camera matrix
    weird = _image(world, T0 + 3.0)
    weird.encoding = '32FC7'
    pub_img.publish(weird)
    short = _image(world, T0 + 3.5)
    short.data = bytes(short.data[:1000])
    pub_img.publish(short)
    zero_k = camera_to_camera_info(world.camera, T0 + 3.6)
    zero_k.k = [0.0] * 9
    pub_info.publish(zero_k)
    assert spin_until(lambda: diag.count('mic_localizer', 'bad images') == 2
                      and diag.count('mic_localizer', 'bad camera_info') == 1, 20.0), diag.values
    # good data afterwards is still used, with the last valid intrinsics
    pub_img.publish(_image(world, T0 + 4.0))
    assert spin_until(lambda: seen(T0 + 4.0) == {'wireless_a', 'wireless_b'}, 20.0)
    assert not seen(T0 + 3.0) and not seen(T0 + 3.5)
    # the camera stops: once the odometry's stamps are mic_timeout past the last image, both are deleted
    _publish_odom(pub_odom, world, T0 + np.arange(10.0, 12.0, 0.05))

    def deleted():
        return {m.text for a in arrays for m in a.markers if m.action == Marker.DELETE
                and time_to_seconds(m.header.stamp) > T0 + 6.0}

    assert spin_until(lambda: deleted() == {'wireless_a', 'wireless_b'}, 20.0), diag.values

    log = proc.log()
    for phrase in ('camera_info', 'image refused', '32FC7', 'camera_info refused'):
        assert phrase in log, f'no warning mentioning {phrase!r}'
    assert proc.running()


def test_simulator_ignores_non_finite_cmd_vel_and_obeys_good_ones(ros_process, ros_node):
    proc = ros_process('simulator', params={'run_tour': False, 'wait_for_subscribers': 0.0,
                                            'rate_factor': 2.0, 'image_rate': 0.5, 'cmd_vel_stamped': False})
    node, spin_until = ros_node('bad_cmd_vel_sender')
    diag = Diag(node)
    odom = []
    node.create_subscription(Odometry, 'odom', odom.append, 50)
    pub = node.create_publisher(Twist, 'cmd_vel', 10)
    assert spin_until(lambda: len(odom) > 5 and pub.get_subscription_count() > 0, 30.0)
    bad = Twist()
    bad.linear.x = float('nan')
    bad.angular.z = float('inf')
    for _ in range(3):
        pub.publish(bad)
        spin_until(lambda: False, 0.05)
    assert spin_until(lambda: diag.count('simulator', 'bad cmd_vel') == 3, 20.0), diag.values
    start = odom[-1].pose.pose.orientation.z
    turn = Twist()
    turn.angular.z = 0.8
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and abs(odom[-1].pose.pose.orientation.z - start) < 0.2:
        pub.publish(turn)
        spin_until(lambda: False, 0.1)
    # the robot turned on the spot under the good commands
    assert abs(odom[-1].pose.pose.orientation.z - start) >= 0.2
    p = odom[-1].pose.pose.position
    assert abs(p.x - odom[0].pose.pose.position.x) < 1e-6 and np.isfinite(p.y)
    assert 'cmd_vel with non-finite values ignored' in proc.log()
    assert proc.running()
