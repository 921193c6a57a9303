# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The world frame is the robot pose's frame: the installed ``source_localizer`` fed by other pose messages.

The node runs as its own process; this test publishes the robot pose as PoseWithCovarianceStamped
on ``amcl_pose`` (``pose_type`` pose_with_covariance, ``-r odom:=amcl_pose``) or as PoseStamped on ``odom``,
in ``map`` while the array file says ``frames.world: odom``, with the wireless microphones in ``map`` and
the audio of the default scenario. The estimates come out in ``map``, the difference from the array file is
counted, a pose in another frame is refused and counted, and the evidence grid saved in ``map`` is refused
with the reason when the node is restarted on odometry in ``odom``. The installed ``mic_localizer`` on
``amcl_pose`` in ``map`` locates the wireless microphones in ``map``.
"""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.image import pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.microphones import microphones_marker_array  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.pose import pose_stamped, pose_with_covariance_stamped  # noqa: E402
from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

T0 = 2_000_000.0  # s: an old recording's stamps, far from the wall clock
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
SL = 'source_localizer'
N_PACKETS = 8
# (pose_type, topic, message class, builder(transform, frame, stamp))
AMCL = ('pose_with_covariance', 'amcl_pose', PoseWithCovarianceStamped,
        lambda T, frame, t: pose_with_covariance_stamped(T, frame, t, (1e-4, 1e-4, 1e-6, 1e-6, 1e-6, 1e-4)))
POSE = ('pose', 'odom', PoseStamped, pose_stamped)
ODOMETRY = ('odometry', 'odom', Odometry, lambda T, frame, t: transform_to_odometry(T, 0.0, 0.0, frame,
                                                                                    'base_link', t))


class Feed:
    """One source_localizer process and a node that feeds it poses, microphones and audio."""

    def __init__(self, ros_process, ros_node, world, pose, params=None):
        pose_type, self.topic, message_class, self.build = pose
        args = ['--ros-args', '-r', f'odom:={self.topic}'] if self.topic != 'odom' else []
        self.proc = ros_process(SL, dict(params or {}, pose_type=pose_type, evidence_period=0.0,
                                         warning_period=0.0, diagnostics_period=0.2), args=args)
        self.world = world
        self.node, self.spin_until = ros_node(f'world_frame_feed_{pose_type}')
        self.diag = {}
        self.sources = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.node.create_subscription(PointStamped, 'source', self.sources.append, RELIABLE)
        self.pub_pose = self.node.create_publisher(message_class, self.topic, RELIABLE)
        self.pub_audio = self.node.create_publisher(PointCloud2, 'audio', RELIABLE)
        self.pub_mics = self.node.create_publisher(MarkerArray, 'microphones', RELIABLE)
        assert self.spin_until(lambda: SL in self.diag and all(
            p.get_subscription_count() > 0 for p in (self.pub_pose, self.pub_audio, self.pub_mics)), 40.0), \
            self.proc.log()

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.name.split(': ')[-1]] = diagnostic_values(s)

    def count(self, key):
        return int(float(self.diag.get(SL, {}).get(key, 0)))

    def poses(self, frame, stamps):
        for t in stamps:
            self.pub_pose.publish(self.build(self.world.base_transform(), frame, t))

    def scene(self, frame):
        """Poses and microphones in ``frame``, then the packets; returns the packets' stamps (ns)."""
        cfg = self.world.config
        T = cfg.packet_samples / cfg.sample_rate
        self.poses(frame, T0 + np.arange(-1.0, N_PACKETS * T + 1.0, 0.05))
        located = [(w.name, w.channel, w.position, 0.01, T0 + 0.5) for w in self.world.scenario.wireless]
        self.pub_mics.publish(microphones_marker_array(located, frame))
        self.spin_until(lambda: False, 0.3)
        stamps = []
        for k in range(N_PACKETS):
            frames = self.world.render_audio(k * T, cfg.packet_samples)
            self.pub_audio.publish(audio_to_pointcloud2(frames, self.world.channel_names, T0 + k * T,
                                                        cfg.base_frame))
            stamps.append(time_to_ns(seconds_to_time(T0 + k * T)))
        return stamps

    def wait_for_source(self, last_stamp):
        assert self.spin_until(lambda: last_stamp in {time_to_ns(m.header.stamp) for m in self.sources}
                               and self.count('packets used') == N_PACKETS, 60.0), \
            (sorted(self.diag.get(SL, {}).items()), self.proc.log())


def test_pose_with_covariance_in_map_gives_sources_in_map_and_the_grid_keeps_its_frame(
        ros_process, ros_node, world, tmp_path):
    grid = tmp_path / 'grid.npz'
    feed = Feed(ros_process, ros_node, world, AMCL, {'persist_path': str(grid)})
    stamps = feed.scene('map')
    feed.wait_for_source(stamps[-1])
    assert {m.header.frame_id for m in feed.sources} == {'map'}
    # the array file says frames.world: odom; every pose in map was counted as the difference
    assert feed.spin_until(lambda: feed.count('pose frame is not frames.world') >= len(stamps), 10.0)
    assert feed.count('odometry in wrong frame') == 0 and feed.count('microphones in wrong frame') == 0
    assert feed.diag[SL]['persistence'] == 'absent'
    assert feed.proc.stop() == 0 and grid.exists()   # the final save, in map
    # restarted on odometry in odom: the grid saved in map is refused with the reason and set aside
    again = Feed(ros_process, ros_node, world, ODOMETRY, {'persist_path': str(grid)})
    again.poses('odom', [T0])
    assert again.spin_until(lambda: again.diag[SL].get('persistence') == 'mismatched', 20.0), \
        (again.diag.get(SL), again.proc.log())
    assert "saved in world frame 'map', the poses are in 'odom'" in again.diag[SL]['persistence message']
    assert again.count('saved grid refused') == 1 and again.count('pose frame is not frames.world') == 0
    assert not grid.exists() and list(tmp_path.glob('grid.npz.mismatched-*'))


def test_pose_stamped_in_map_gives_sources_in_map_and_a_pose_in_another_frame_is_refused(
        ros_process, ros_node, world):
    feed = Feed(ros_process, ros_node, world, POSE)
    stamps = feed.scene('map')
    feed.wait_for_source(stamps[-1])
    assert {m.header.frame_id for m in feed.sources} == {'map'}
    used = feed.count('odometry messages')
    feed.poses('odom', [T0 + 10.0, T0 + 10.05, T0 + 10.1])   # another frame than the poses before
    assert feed.spin_until(lambda: feed.count('odometry in wrong frame') == 3, 20.0), feed.diag.get(SL)
    assert feed.count('odometry messages') == used       # none of them was buffered
    assert 'pose refused' in feed.proc.log() and feed.proc.running()


def test_mic_localizer_on_amcl_pose_in_map_locates_the_microphones_in_map(ros_process, ros_node, world):
    _, topic, message_class, build = AMCL
    proc = ros_process('mic_localizer', {'pose_type': 'pose_with_covariance', 'warning_period': 0.0},
                       args=['--ros-args', '-r', f'odom:={topic}'])
    node, spin_until = ros_node('world_frame_camera')
    arrays, progress = [], []
    node.create_subscription(MarkerArray, 'microphones', arrays.append, RELIABLE)
    node.create_subscription(Header, 'microphones_progress', progress.append, RELIABLE)
    pub_pose = node.create_publisher(message_class, topic, RELIABLE)
    pub_img = node.create_publisher(Image, 'image_raw', RELIABLE)
    pub_info = node.create_publisher(CameraInfo, 'camera_info', RELIABLE)
    assert spin_until(lambda: all(p.get_subscription_count() > 0 for p in (pub_pose, pub_img, pub_info)),
                      30.0), proc.log()
    for t in T0 + np.arange(0.0, 3.0, 0.05):
        pub_pose.publish(build(world.base_transform(), 'map', t))
    gray = world.render_image().gray

    def located_both():
        return len([m for a in arrays for m in a.markers if m.action == Marker.ADD]) >= 2 and progress

    # like a camera driver, camera_info with every image: one lost early message does not end the test
    for t in T0 + 1.0 + 0.1 * np.arange(10):
        pub_info.publish(camera_to_camera_info(world.camera, t))
        spin_until(lambda: False, 0.2)
        pub_img.publish(pixels_to_image(gray, 'mono8', world.config.camera.frame, t))
        if spin_until(located_both, 3.0):
            break
    assert spin_until(located_both, 30.0), proc.log()
    located = [m for a in arrays for m in a.markers if m.action == Marker.ADD]
    assert {m.text for m in located} == {'wireless_a', 'wireless_b'}
    assert {m.header.frame_id for m in located} == {'map'} and progress[-1].frame_id.startswith('map')
