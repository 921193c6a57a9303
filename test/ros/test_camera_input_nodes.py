# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Cameras as they come: the installed ``mic_localizer`` fed by each kind of camera, as a separate process.

A test node publishes the robot pose, a camera_info and one rendered image of the default scenario (the
robot at its first tour stop, both wireless microphones in view) and waits for both microphones on
``microphones``, near their true positions. The cameras: a reliable and a best-effort publisher (with
``image_qos`` reliable and sensor_data; a best-effort publisher does not connect to a reliable
subscription), an ``image_rect`` with a camera_info that has only P (``rectified``; its non-zero D is
warned and counted), a ``yuv422`` image, and a jpeg CompressedImage on ``image_raw/compressed``
(``compressed``). A republished copy of an image is dropped before decoding and counted. The node
processes images without helper threads of BLAS or OpenCV unless the environment asks for them
(`core.blas_threads`).
"""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage, Image  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.image import pixels_to_compressed, pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.vision.image_encoding import encode_image  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

T0 = 2_000_000.0  # s: an old recording's stamps, far from the wall clock
ML = 'mic_localizer'
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
#: m: a located microphone lies this close to its true position (one image, marker pose noise)
POSITION_TOLERANCE_M = 0.1


def _mono(world, stamp):
    return pixels_to_image(world.render_image().gray, 'mono8', world.config.camera.frame, stamp)


def _yuv422(world, stamp):
    bgr = world.render_image().image_bgr
    data, step = encode_image(bgr, 'yuv422')
    msg = pixels_to_image(np.zeros(bgr.shape[:2], np.uint8), 'mono8', world.config.camera.frame, stamp)
    msg.encoding, msg.step, msg.data = 'yuv422', step, data
    return msg


def _jpeg(world, stamp):
    return pixels_to_compressed(world.render_image().image_bgr, 'jpeg', world.config.camera.frame, stamp)


def _info(world, stamp):
    return camera_to_camera_info(world.camera, stamp)


def _p_only_info(world, stamp):
    """An image_rect's camera_info: K zero (refused unless rectified), P the camera, D left over."""
    msg = camera_to_camera_info(world.camera, stamp)
    msg.k = [0.0] * 9
    msg.d = [-0.2, 0.05, 0.0, 0.0, 0.0]
    return msg


class Camera:
    """One mic_localizer process and a test node publishing the pose, a camera_info and images to it."""

    def __init__(self, ros_process, ros_node, world, params, image_topic='image_raw', image_class=Image,
                 qos=RELIABLE, name='camera', args=(), env=None):
        self.proc = ros_process(ML, dict(params, warning_period=0.0, diagnostics_period=0.2), args=args,
                                env=env)
        self.world = world
        self.node, self.spin_until = ros_node(f'camera_input_{name}')
        self.arrays, self.diag = [], {}
        self.node.create_subscription(MarkerArray, 'microphones', self.arrays.append, RELIABLE)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.pub_pose = self.node.create_publisher(Odometry, 'odom', RELIABLE)
        self.pub_img = self.node.create_publisher(image_class, image_topic, qos)
        self.pub_info = self.node.create_publisher(CameraInfo, 'camera_info', qos)
        assert self.spin_until(lambda: ML in self.diag and self.pub_pose.get_subscription_count() > 0,
                               30.0), self.proc.log()

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.name.split(': ')[-1]] = diagnostic_values(s)

    def count(self, key):
        return int(float(self.diag.get(ML, {}).get(key, 0)))

    def connected(self, timeout=10.0):
        return self.spin_until(lambda: self.pub_img.get_subscription_count() > 0
                               and self.pub_info.get_subscription_count() > 0, timeout)

    def show(self, image, info=_info, copies=1):
        """Poses around T0 + 1, the camera_info, then ``copies`` of one image stamped T0 + 1."""
        for t in T0 + np.arange(0.0, 3.0, 0.05):
            self.pub_pose.publish(transform_to_odometry(self.world.base_transform(), 0.0, 0.0, 'odom',
                                                        'base_link', t))
        self.pub_info.publish(info(self.world, T0 + 1.0))
        self.spin_until(lambda: False, 0.3)
        msg = image(self.world, T0 + 1.0)
        for _ in range(copies):
            self.pub_img.publish(msg)
            self.spin_until(lambda: False, 0.2)

    def located(self, timeout=30.0):
        """The microphones located (name -> position), after both were published (or ``timeout``)."""
        def adds():
            return {m.text: np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
                    for a in self.arrays for m in a.markers if m.action == Marker.ADD}
        self.spin_until(lambda: len(adds()) >= 2, timeout)
        return adds()

    def assert_located(self):
        located = self.located()
        truth = {w.name: np.asarray(w.position, float) for w in self.world.scenario.wireless}
        assert set(located) == set(truth), (located, self.diag.get(ML), self.proc.log())
        for name, position in located.items():
            assert np.linalg.norm(position - truth[name]) < POSITION_TOLERANCE_M, (name, position, truth)


@pytest.mark.parametrize('image_qos, qos', [('reliable', RELIABLE), ('sensor_data', BEST_EFFORT),
                                            ('sensor_data', RELIABLE)])
def test_reliable_and_best_effort_cameras_are_delivered(ros_process, ros_node, world, image_qos, qos):
    cam = Camera(ros_process, ros_node, world, {'image_qos': image_qos}, qos=qos,
                 name=f'{image_qos}_{qos.reliability.name.lower()}')
    assert cam.connected(), cam.proc.log()
    cam.show(_mono, copies=2)   # the second copy: a camera that republishes
    cam.assert_located()
    if qos.reliability == ReliabilityPolicy.RELIABLE:  # best effort may lose a copy of a large image
        assert cam.spin_until(lambda: cam.count('images duplicated') == 1, 10.0), cam.diag.get(ML)
    assert cam.count('images received') == 1


def test_a_best_effort_camera_does_not_connect_to_image_qos_reliable(ros_process, ros_node, world):
    cam = Camera(ros_process, ros_node, world, {'image_qos': 'reliable'}, qos=BEST_EFFORT, name='mismatch')
    assert not cam.connected(timeout=3.0)


def test_rectified_image_with_a_p_only_camera_info_locates_the_markers(ros_process, ros_node, world):
    cam = Camera(ros_process, ros_node, world, {'rectified': True}, image_topic='image_rect',
                 name='rectified', args=['--ros-args', '-r', 'image_raw:=image_rect'])
    assert cam.connected(), cam.proc.log()
    cam.show(_mono, info=_p_only_info)
    cam.assert_located()
    assert cam.spin_until(lambda: cam.count('rectified but distorted camera_info') >= 1, 10.0), cam.diag
    assert cam.count('bad camera_info') == 0


def test_without_rectified_a_p_only_camera_info_is_refused(ros_process, ros_node, world):
    cam = Camera(ros_process, ros_node, world, {}, name='unrectified')
    assert cam.connected(), cam.proc.log()
    cam.show(_mono, info=_p_only_info)
    assert cam.spin_until(lambda: cam.count('bad camera_info') >= 1, 10.0), cam.diag.get(ML)
    assert not cam.located(timeout=2.0)


def test_yuv422_image_locates_the_markers(ros_process, ros_node, world):
    # 600 kB per image: reliable, as a best-effort reader can lose a fragment of such a message
    cam = Camera(ros_process, ros_node, world, {'image_qos': 'reliable'}, name='yuv422')
    assert cam.connected(), cam.proc.log()
    cam.show(_yuv422)
    cam.assert_located()


def test_jpeg_compressed_image_locates_the_markers(ros_process, ros_node, world):
    cam = Camera(ros_process, ros_node, world, {'compressed': True}, image_topic='image_raw/compressed',
                 image_class=CompressedImage, name='jpeg')
    assert cam.connected(), cam.proc.log()
    cam.show(_jpeg)
    cam.assert_located()
    assert cam.count('bad images') == 0


def own_threads(pid):
    """The threads of process ``pid`` that carry its name (a thread pool's do; DDS names its own)."""
    tasks = Path(f'/proc/{pid}/task')
    main = (tasks / str(pid) / 'comm').read_text().strip()
    return sum(1 for t in tasks.iterdir() if (t / 'comm').read_text().strip() == main)


def test_images_are_processed_without_blas_or_opencv_helper_threads(ros_process, ros_node, world):
    """Helper threads appear only when the environment asks for two BLAS and two OpenCV threads."""
    counts = {}
    for name, env in (('default', {}), ('two', {'OPENBLAS_NUM_THREADS': '2', 'OPENCV_FOR_THREADS_NUM': '2'})):
        cam = Camera(ros_process, ros_node, world, {}, name=f'threads_{name}', env=env)
        assert cam.connected(), cam.proc.log()
        cam.show(_mono)
        cam.assert_located()
        counts[name] = own_threads(cam.proc.pid)
        cam.proc.stop()
    assert counts['two'] > counts['default'], counts  # by default: fewer than the libraries' own two
