# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Message codecs (ros.codecs): round trips through real ROS messages and every malformed input refused."""

import math

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointField  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from dynarray_ros.audio.audio_packet import AudioPacketError  # noqa: E402
from dynarray_ros.core.diagnostics import Diagnostics, WARN  # noqa: E402
from dynarray_ros.core.geometry import quaternion_to_matrix, Transform  # noqa: E402
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2, names_of, pointcloud2_to_audio  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_info_to_dict, camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_array, diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.evidence_grid import cloud_fields, evidence_cloud  # noqa: E402
from dynarray_ros.ros.codecs.image import image_to_gray, pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.microphones import (  # noqa: E402
    marker_array_to_microphones, microphones_marker_array)
from dynarray_ros.ros.codecs.odometry import odometry_to_transform, transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.sources import (  # noqa: E402
    point_stamped, point_stamped_to_position, sources_marker_array)
from dynarray_ros.ros.codecs.stamps import (  # noqa: E402
    ConversionError, ns_to_time, seconds_to_time, time_to_ns, time_to_seconds)
from dynarray_ros.vision.camera_model import CameraModel, CameraModelError  # noqa: E402
from dynarray_ros.vision.image_encoding import encode_image, ImageEncodingError  # noqa: E402

NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']
FS = 11025


def _tones(n=2048, fs=FS):
    t = np.arange(n) / fs
    return np.stack([0.5 * np.sin(2 * np.pi * f * t) for f in (300, 450, 600, 750)]).astype(np.float32)


# ---------------------------------------------------------------------------------------------- time

def test_time_round_trips_are_exact():
    for ns in (0, 1, 999_999_999, 1_765_000_000_123_456_789, 2 ** 31 * 10 ** 9 - 1):
        t = ns_to_time(ns)
        assert time_to_ns(t) == ns and 0 <= t.nanosec < 10 ** 9
    t = seconds_to_time(1765000000.25)
    assert (t.sec, t.nanosec) == (1765000000, 250_000_000)
    # a stamp that floating-point multiplication by 1e9 would get wrong is split exactly
    s = 1765000000.123456
    assert abs(time_to_seconds(seconds_to_time(s)) - s) <= 2.4e-7
    t = seconds_to_time(0.9999999999)  # rounds up into the next second, carried
    assert (t.sec, t.nanosec) == (1, 0)
    for bad in (-1e-9, math.nan, math.inf):
        with pytest.raises(ConversionError):
            seconds_to_time(bad)
    with pytest.raises(ConversionError, match='int32'):
        ns_to_time(2 ** 31 * 10 ** 9)


# ---------------------------------------------------------------------------------------------- audio

def test_audio_message_round_trip():
    x = _tones()
    stamp_ns = 1_765_000_000_123_456_789
    msg = audio_to_pointcloud2(x, NAMES, stamp_ns, 'base_link')
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 2048, 16, 16 * 2048)
    assert msg.is_dense and not msg.is_bigendian and msg.header.frame_id == 'base_link'
    assert time_to_ns(msg.header.stamp) == stamp_ns
    assert names_of(msg) == NAMES
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    d = pointcloud2_to_audio(msg, expected_names=NAMES)
    np.testing.assert_array_equal(d.frames, x)
    # the dominant frequency of each named channel survives the trip
    spec = np.abs(np.fft.rfft(d.frames, axis=1))
    freqs = np.fft.rfftfreq(2048, 1 / FS)[spec.argmax(axis=1)]
    np.testing.assert_allclose(freqs, [300, 450, 600, 750], atol=FS / 2048)


def _bad_audio(case):
    x = _tones(256)
    msg = audio_to_pointcloud2(x, NAMES, 0, 'base_link')
    if case == 'wrong_names':
        for f, n in zip(msg.fields, ('a', 'b', 'c', 'd')):
            f.name = n
    elif case == 'duplicate_names':
        msg.fields[3].name = 'robot_left'
    elif case == 'wrong_count':
        msg.fields = msg.fields[:3]
    elif case == 'non_float32':
        msg.fields[1].datatype = PointField.INT16
    elif case == 'width_zero':
        msg.width, msg.row_step, msg.data = 0, 0, b''
    elif case == 'huge':
        msg.width, msg.row_step = 1 << 22, 16 << 22
    elif case == 'truncated':
        msg.data = bytes(msg.data)[:1000]
    return msg


AUDIO_ERRORS = {
    'wrong_names': 'no field is a microphone of the array',
    'duplicate_names': 'duplicate channel name(s): robot_left',
    'wrong_count': 'point_step inconsistent: 16 bytes per sample for 3 FLOAT32 fields',
    'non_float32': "field 'robot_right' has datatype INT16",
    'width_zero': 'width (number of samples) must be positive',
    'huge': 'exceeds the limit of 1048576',
    'truncated': 'truncated data: 1000 bytes',
}


@pytest.mark.parametrize('case', sorted(AUDIO_ERRORS))
def test_bad_audio_message_raises_packet_error(case):
    with pytest.raises(AudioPacketError) as err:
        pointcloud2_to_audio(_bad_audio(case), expected_names=NAMES)
    assert AUDIO_ERRORS[case] in str(err.value)


def test_nan_inf_dead_and_clipped_channels_are_flagged_not_refused():
    x = _tones()
    x[0, 5] = np.nan
    x[1, 9] = -np.inf
    x[2] = 0.0
    x[3] = np.clip(4 * x[3], -1, 1)
    d = pointcloud2_to_audio(audio_to_pointcloud2(x, NAMES, 0, 'base_link'), expected_names=NAMES)
    assert d.nonfinite.tolist() == [True, True, False, False]
    assert d.constant.tolist() == [False, False, True, False]
    assert d.clipped.tolist() == [False, False, False, True]
    assert not d.usable.any()


# ---------------------------------------------------------------------------------------------- images

def _image(encoding='bgr8', w=16, h=12, padding=0):
    rng = np.random.default_rng(3)
    bgr = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    data, step = encode_image(bgr, encoding, padding=padding)
    return Image(height=h, width=w, encoding=encoding, is_bigendian=0, step=step, data=data), bgr


@pytest.mark.parametrize('encoding', ['mono8', 'mono16', 'bgr8', 'rgb8', 'bgra8', 'rgba8', 'bayer_rggb8',
                                      'bayer_bggr8', 'bayer_gbrg8', 'bayer_grbg8', 'yuv422', 'uyvy',
                                      'yuv422_yuy2', 'yuyv'])
def test_every_contract_encoding_decodes_to_gray(encoding):
    msg, bgr = _image(encoding, w=32, h=24, padding=3)
    gray = image_to_gray(msg).gray
    assert gray.shape == (24, 32) and gray.dtype == np.uint8
    if encoding in ('bgr8', 'rgb8', 'bgra8', 'rgba8'):
        expected = 0.114 * bgr[..., 0] + 0.587 * bgr[..., 1] + 0.299 * bgr[..., 2]
        assert np.abs(gray.astype(float) - expected).max() <= 1.0


IMAGE_ERRORS = {
    'unknown_encoding': ('yuv420', 'unknown image encoding'),
    'zero_size': ('zero', 'image size must be positive'),
    'wrong_step': ('step', 'is smaller than width'),
    'truncated': ('trunc', 'truncated image data'),
}


@pytest.mark.parametrize('case', sorted(IMAGE_ERRORS))
def test_bad_image_raises_encoding_error(case):
    msg, _ = _image()
    if case == 'unknown_encoding':
        msg.encoding = 'yuv420'
    elif case == 'zero_size':
        msg.width = 0
    elif case == 'wrong_step':
        msg.step = msg.width * 3 - 1
    else:
        msg.data = bytes(msg.data)[:-10]
    with pytest.raises(ImageEncodingError, match=IMAGE_ERRORS[case][1]):
        image_to_gray(msg)


@pytest.mark.parametrize('encoding', ['mono8', 'bayer_rggb8', 'bayer_grbg8', 'bgr8', 'rgb8'])
def test_image_round_trip_gives_back_the_pixels(encoding):
    rng = np.random.default_rng(5)
    shape = (12, 16, 3) if encoding in ('bgr8', 'rgb8') else (12, 16)
    pixels = rng.integers(0, 256, shape, dtype=np.uint8)
    msg = pixels_to_image(pixels, encoding, 'camera_optical', 1765000000.5)
    assert (msg.width, msg.height, msg.encoding, msg.header.frame_id) == (16, 12, encoding, 'camera_optical')
    assert time_to_ns(msg.header.stamp) == 1765000000_500_000_000
    d = image_to_gray(msg)
    if encoding == 'mono8':
        np.testing.assert_array_equal(d.gray, pixels)
    elif encoding.startswith('bayer_'):
        assert d.bayer_pattern == encoding[len('bayer_'):-1]
        np.testing.assert_array_equal(d.mosaic, pixels)
    else:
        np.testing.assert_array_equal(d.color_bgr, pixels)  # rgb8 is written in RGB order, read back as BGR


def test_camera_info_round_trip_gives_back_the_model():
    camera = CameraModel(640, 480, np.array([[500.0, 0.0, 319.5], [0.0, 510.0, 239.5], [0.0, 0.0, 1.0]]),
                         D=[0.1, -0.05, 0.001, -0.002, 0.01], frame_id='camera_optical')
    d = camera_info_to_dict(camera_to_camera_info(camera, 12_000_000_005))
    assert d.pop('stamp_ns') == 12_000_000_005
    assert d == camera.to_camera_info_dict()
    back = CameraModel.from_camera_info(d)
    np.testing.assert_array_equal(back.K, camera.K)
    np.testing.assert_array_equal(back.D, camera.D)
    assert (back.width, back.height, back.distortion_model) == (640, 480, 'plumb_bob')


def test_camera_info_dict_builds_the_model_and_bad_info_is_refused():
    info = CameraInfo(width=640, height=480, distortion_model='plumb_bob')
    info.k = [500.0, 0.0, 319.5, 0.0, 510.0, 239.5, 0.0, 0.0, 1.0]
    info.d = [0.1, -0.05, 0.0, 0.0, 0.0]
    info.header.frame_id = 'camera_optical'
    info.header.stamp = Time(sec=12, nanosec=5)
    d = camera_info_to_dict(info)
    assert d['stamp_ns'] == 12 * 10 ** 9 + 5 and d['frame_id'] == 'camera_optical'
    model = CameraModel.from_camera_info(d)
    assert (model.fx, model.fy, model.cx, model.cy) == (500.0, 510.0, 319.5, 239.5)
    # the principal point projects onto the optical axis
    np.testing.assert_allclose(model.project(np.array([[0.0, 0.0, 2.0]])), [[319.5, 239.5]])
    info.k = [0.0] * 9
    with pytest.raises(CameraModelError, match='all zeros'):
        CameraModel.from_camera_info(camera_info_to_dict(info))
    info.k = [500.0, 0.0, 319.5, 0.0, 510.0, 239.5, 0.0, 0.0, 1.0]
    info.distortion_model = 'fisheye_v9'
    with pytest.raises(CameraModelError, match='unknown distortion_model'):
        CameraModel.from_camera_info(camera_info_to_dict(info))


# ---------------------------------------------------------------------------------------------- odometry

def _odom(pos=(1.0, 2.0, 0.0), yaw=0.5):
    msg = Odometry()
    msg.header.stamp = Time(sec=100, nanosec=250_000_000)
    msg.header.frame_id = 'odom'
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = pos
    msg.pose.pose.orientation.z = math.sin(yaw / 2)
    msg.pose.pose.orientation.w = math.cos(yaw / 2)
    return msg


def test_odometry_to_transform_maps_base_points_into_the_world():
    stamp, T = odometry_to_transform(_odom())
    assert stamp == 100_250_000_000
    # a point 1 m ahead of the robot lies 1 m along the heading from the robot's position
    np.testing.assert_allclose(T.apply(np.array([[1.0, 0.0, 0.0]]))[0],
                               [1.0 + math.cos(0.5), 2.0 + math.sin(0.5), 0.0], atol=1e-12)


@pytest.mark.parametrize('case,message', [('nan_position', 'position is not finite'),
                                          ('nan_quaternion', 'not finite'),
                                          ('non_unit', 'not a unit quaternion'),
                                          ('zero_quaternion', 'not a unit quaternion')])
def test_bad_odometry_raises_conversion_error(case, message):
    msg = _odom()
    q = msg.pose.pose.orientation
    if case == 'nan_position':
        msg.pose.pose.position.y = math.nan
    elif case == 'nan_quaternion':
        q.x = math.nan
    elif case == 'non_unit':
        q.w *= 2.0
    else:
        q.x = q.y = q.z = q.w = 0.0
    with pytest.raises(ConversionError, match=message):
        odometry_to_transform(msg)


def test_odometry_round_trip_gives_back_the_pose():
    yaw = 2.5
    pose = Transform.from_pose([1.5, -0.25, 0.0], [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    variances = (1e-6, 2e-6, 1e-9, 1e-9, 1e-9, 3e-6)
    msg = transform_to_odometry(pose, 0.3, -0.2, 'odom', 'base_link', 100.25, variances)
    assert (msg.header.frame_id, msg.child_frame_id) == ('odom', 'base_link')
    assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (0.3, -0.2)
    np.testing.assert_array_equal(np.diag(np.reshape(msg.pose.covariance, (6, 6))), variances)
    stamp, back = odometry_to_transform(msg)
    assert stamp == 100_250_000_000
    np.testing.assert_array_equal(back.translation, pose.translation)
    np.testing.assert_allclose(back.rotation, pose.rotation, atol=1e-15)
    assert not np.any(transform_to_odometry(pose, 0.0, 0.0, 'odom', 'base_link', 0).pose.covariance)


def test_slightly_non_unit_odometry_quaternion_is_normalised():
    msg = _odom(yaw=1.0)
    msg.pose.pose.orientation.w *= 1.001
    _, T = odometry_to_transform(msg)
    q = T.quaternion
    np.testing.assert_allclose(T.rotation, quaternion_to_matrix(q), atol=1e-12)
    assert np.linalg.det(T.rotation) == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------- markers, grid

def test_microphone_markers_round_trip_and_delete():
    located = [('wireless_a', 2, np.array([1.0, 0.5, 0.8]), 0.02, 5_000_000_001)]
    msg = microphones_marker_array(located, 'odom', lost=[(3, 5_000_000_001)])
    sphere, gone = msg.markers
    assert (sphere.ns, sphere.id, sphere.type, sphere.text) == ('microphones', 2, Marker.SPHERE, 'wireless_a')
    assert sphere.scale.x == pytest.approx(0.06) and sphere.header.frame_id == 'odom'
    assert gone.action == Marker.DELETE and gone.id == 3
    back, deleted = marker_array_to_microphones(msg)
    name, channel, pos, sigma, stamp = back[0]
    assert (name, channel, stamp, deleted) == ('wireless_a', 2, 5_000_000_001, [3])
    np.testing.assert_allclose(pos, [1.0, 0.5, 0.8])
    assert sigma == pytest.approx(0.02)
    sphere.pose.position.x = math.nan
    with pytest.raises(ConversionError, match='non-finite'):
        marker_array_to_microphones(msg)


def test_sources_markers_clear_then_label_each_cluster():
    class C:
        def __init__(self, c, ll, n):
            self.centroid, self.log_likelihood, self.n_cells = np.array(c), ll, n

    msg = sources_marker_array([C([1, 2, 1], 42.0, 30), C([-1, 0, 1], 7.5, 4)], 'odom', 1.5)
    assert msg.markers[0].action == Marker.DELETEALL
    texts = [m.text for m in msg.markers if m.type == Marker.TEXT_VIEW_FACING]
    assert texts == ['L=42.0', 'L=7.5']
    spheres = [m for m in msg.markers if m.type == Marker.SPHERE]
    assert [m.pose.position.x for m in spheres] == [1.0, -1.0]
    assert len({(m.ns, m.id) for m in msg.markers[1:]}) == 4


def test_point_stamped_round_trip_and_non_finite_refused():
    msg = point_stamped([1.25, -0.5, 0.75], 'odom', 7_000_000_003)
    assert msg.header.frame_id == 'odom'
    stamp, position = point_stamped_to_position(msg)
    assert stamp == 7_000_000_003 and position.tolist() == [1.25, -0.5, 0.75]
    msg.point.z = math.inf
    with pytest.raises(ConversionError, match='not finite'):
        point_stamped_to_position(msg)


def test_evidence_cloud_round_trip():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, (500, 3))
    p = rng.uniform(0, 1, 500)
    msg = evidence_cloud(pts, p, 'odom', 2.0)
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'intensity']
    assert msg.point_step == 16 and msg.width == 500 and msg.is_dense
    back = cloud_fields(msg, ['x', 'y', 'z', 'intensity'])
    np.testing.assert_allclose(back[:, :3], pts, atol=1e-6)
    np.testing.assert_allclose(back[:, 3], p, atol=1e-7)
    empty = evidence_cloud(np.zeros((0, 3)), np.zeros(0), 'odom', 2.0)
    assert cloud_fields(empty, ['x']).shape == (0, 1)
    with pytest.raises(ConversionError, match='no field'):
        cloud_fields(msg, ['rgb'])
    with pytest.raises(ConversionError, match='500 points but 3'):
        evidence_cloud(pts, p[:3], 'odom', 2.0)


def test_diagnostic_array_carries_level_and_values():
    d = Diagnostics('dynarray_ros: audio_capture', hardware_id='pulse')
    d.count('dropped packets', 2)
    d.report(WARN, 'input overflow', now=1.0)
    msg = diagnostic_array([d.status(1.5)], ns_to_time(1_500_000_000))
    st_ = msg.status[0]
    assert st_.level == DiagnosticStatus.WARN and st_.message == 'input overflow'
    assert diagnostic_values(st_)['dropped packets'] == '2' and st_.hardware_id == 'pulse'


# ---------------------------------------------------------------------------------------------- fuzz

@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(width=st.integers(-2, 40), height=st.integers(-2, 30), step=st.integers(-4, 200),
       encoding=st.sampled_from(['mono8', 'mono16', 'bgr8', 'rgba8', 'bayer_rggb8', 'bayer_grbg8', 'yuv422',
                                 '', 'MONO8']),
       data=st.binary(max_size=3000), big=st.booleans())
def test_fuzz_image_only_encoding_errors_escape(width, height, step, encoding, data, big):
    msg = Image(encoding=encoding, data=data, is_bigendian=int(big))
    # message fields are unsigned: out-of-range values are what a malformed header decodes to
    msg.width, msg.height, msg.step = max(width, 0), max(height, 0), max(step, 0)
    try:
        out = image_to_gray(msg)
    except ImageEncodingError:
        return
    assert out.gray.shape == (msg.height, msg.width) and out.gray.dtype == np.uint8


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(names=st.lists(st.sampled_from(NAMES + ['spare', '']), min_size=0, max_size=6),
       datatypes=st.lists(st.sampled_from([PointField.FLOAT32, PointField.FLOAT32, PointField.INT8]),
                          min_size=6, max_size=6),
       width=st.integers(0, 64), point_step=st.integers(0, 32), cut=st.integers(0, 20), big=st.booleans())
def test_fuzz_audio_message_only_packet_errors_escape(names, datatypes, width, point_step, cut, big):
    msg = audio_to_pointcloud2(_tones(64), NAMES, 0, 'base_link')
    msg.fields = [PointField(name=n, offset=4 * i, datatype=dt, count=1)
                  for i, (n, dt) in enumerate(zip(names, datatypes))]
    msg.width, msg.point_step, msg.row_step, msg.is_bigendian = width, point_step, point_step * width, big
    msg.data = bytes(msg.data)[:max(0, point_step * width - cut)]
    try:
        d = pointcloud2_to_audio(msg, expected_names=NAMES)
    except AudioPacketError:
        return
    assert d.frames.shape == (len(d.names), width) and set(d.names) <= set(NAMES)
