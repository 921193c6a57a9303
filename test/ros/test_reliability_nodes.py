# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Reliability of the installed nodes: bad input, faults, parameters, persistence (issue 6, node side).

One source_localizer and one mic_localizer (in namespace ``/cam``) run for the whole module; the test
drives them with messages it publishes, with stamps of an old recording that only ever advance. Each bad
input case sends a good packet (or image), the bad one, and a good one again, then checks the
diagnostics counter named for the problem, the warning in the log, and that both good ones were used.
"""

from pathlib import Path
import time

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from conftest import call_service, DOMAIN_ID, format_param, installed_exe, NodeProcess  # noqa: E402
from dynarray_ros.core.array_config import load_array_config  # noqa: E402
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2  # noqa: E402
from dynarray_ros.ros.codecs.diagnostics import diagnostic_values  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_to_camera_info  # noqa: E402
from dynarray_ros.ros.codecs.image import pixels_to_image  # noqa: E402
from dynarray_ros.ros.codecs.microphones import microphones_marker_array  # noqa: E402
from dynarray_ros.ros.codecs.odometry import transform_to_odometry  # noqa: E402
from dynarray_ros.ros.codecs.stamps import seconds_to_time, time_to_ns, time_to_seconds  # noqa: E402
from dynarray_ros.ros.node_parameters import LIVE_PACKET_QUEUE  # noqa: E402
from dynarray_ros.ros.simulated_sensors import ODOMETRY_POSE_VARIANCES  # noqa: E402
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,  # noqa: E402
                                                         SimulatedWorld)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
T0 = 2_000_000.0  # s: an old recording's stamps
RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
SL = 'source_localizer'
ML = 'mic_localizer'
ML_ODOM_WAIT = 10.0  # s


class Rig:
    """The node processes, a driver node on its own context, and the stamps handed out so far."""

    def __init__(self, env, tmp):
        self.env = env
        self.tmp = tmp
        cfg = load_array_config(ROOT / 'config' / 'array.yaml')
        sc = load_scenario(default_scenario_file(), cfg)
        w = SimulatedWorld(sc, cfg, run_tour=False)
        stop = sc.tour[0]
        w.robot.x, w.robot.y, w.robot.yaw = float(stop.position[0]), float(stop.position[1]), float(stop.yaw)
        self.world, self.cfg = w, cfg
        self.T = cfg.packet_samples / cfg.sample_rate
        self.names = w.channel_names
        self.frames = [w.render_audio(k * self.T, cfg.packet_samples) for k in range(4)]
        self.k = 0  # next audio slot
        self.image_t = T0  # next image stamp
        self.persist = tmp / 'evidence.npz'
        self.procs = []
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node('reliability_driver', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        n = self.node
        self.diag = {}
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.estimates = set()
        n.create_subscription(PointStamped, 'source', lambda m: self.estimates.add(time_to_ns(
            m.header.stamp)), RELIABLE)
        self.cam_arrays = []
        n.create_subscription(MarkerArray, '/cam/microphones', self.cam_arrays.append, RELIABLE)
        self.pub_audio = n.create_publisher(PointCloud2, 'audio', RELIABLE)
        self.pub_odom = n.create_publisher(Odometry, 'odom', RELIABLE)
        self.pub_mics = n.create_publisher(MarkerArray, 'microphones', RELIABLE)
        self.pub_img = n.create_publisher(Image, '/cam/image_raw', RELIABLE)
        self.pub_info = n.create_publisher(CameraInfo, '/cam/camera_info', RELIABLE)
        self.pub_cam_odom = n.create_publisher(Odometry, '/cam/odom', RELIABLE)
        # time_jump 3600: the cases here jump their stamps ahead by minutes between tests (stamp jumps
        # themselves: test_time_and_trust_nodes.py)
        self.sl = self.start(SL, {'persist_path': str(self.persist), 'persist_period': 0.5,
                                  'diagnostics_period': 0.2, 'evidence_period': 100.0, 'rate_window': 1.0,
                                  'warning_period': 0.0, 'time_jump': 3600.0,
                                  'extraction.period': 0.0})  # a source per packet: used packets by stamp
        # odom_wait: the odometry is published before the images, but on a loaded machine its callbacks
        # can trail the worker by more than the default 1 s (CI once skipped an image for that)
        # max_image_lag 0: every image is processed, which the tests count on (one test sets a lag)
        self.ml = self.start(ML, {'diagnostics_period': 0.2, 'warning_period': 0.0,
                                  'odom_wait': ML_ODOM_WAIT, 'max_image_lag': 0.0,
                                  'image_qos': 'reliable', 'time_jump': 3600.0}, ns='/cam')
        assert self.spin_until(lambda: SL in self.diag and ML in self.diag
                               and self.pub_audio.get_subscription_count() > 0
                               and self.pub_mics.get_subscription_count() > 0
                               and self.pub_img.get_subscription_count() > 0
                               and self.pub_info.get_subscription_count() > 0, 40.0), self.logs()

    # -------------------------------------------------------------- plumbing
    def start(self, name, params, ns=None, args=()):
        argv = [str(installed_exe(name)), '--ros-args']
        if ns:
            argv += ['-r', f'__ns:={ns}']
        for key, value in params.items():
            argv += ['-p', f'{key}:={format_param(value)}']
        p = NodeProcess(name, argv + list(args), self.env, self.tmp / f'{name}-{len(self.procs)}.log')
        self.procs.append(p)
        return p

    def logs(self):
        return '\n'.join(f'----- {p.name}\n{p.log()[-4000:]}' for p in self.procs)

    def _on_diag(self, msg):
        for s in msg.status:
            self.diag[s.name.split(': ')[-1]] = diagnostic_values(s)

    def spin_until(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def spin(self, seconds):
        self.spin_until(lambda: False, seconds)

    def count(self, node, key):
        return int(float(self.diag.get(node, {}).get(key, 0)))

    def value(self, node, key):
        return self.diag.get(node, {}).get(key)

    def close(self):
        for p in self.procs:
            p.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()

    # -------------------------------------------------------------- audio side
    def stamp(self, k):
        return T0 + k * self.T

    def ns(self, k):
        return time_to_ns(seconds_to_time(self.stamp(k)))

    def take(self, n=1):
        k = self.k
        self.k += n
        return k

    def odom(self, t0, t1, pub=None, step=0.05):
        for t in np.arange(t0, t1, step):
            (pub or self.pub_odom).publish(transform_to_odometry(
                self.world.base_transform(), 0.0, 0.0, self.cfg.world_frame, self.cfg.base_frame, t,
                ODOMETRY_POSE_VARIANCES))

    def microphones(self, stamp, positions=None):
        located = [(w.name, w.channel, w.position if positions is None else positions[w.name], 0.01, stamp)
                   for w in self.world.scenario.wireless]
        self.pub_mics.publish(microphones_marker_array(located, self.cfg.world_frame))

    def prepare(self, k0, k1, odom=True, mics=True):
        """Odometry and wireless sightings covering slots k0..k1."""
        if odom:
            self.odom(self.stamp(k0) - 0.3, self.stamp(k1) + 0.3)
        if mics:
            self.microphones(self.stamp(k0) - 0.05)
        self.spin(0.1)

    def packet(self, k, names=None, frames=None, stamp=None):
        frames = self.frames[k % 4] if frames is None else frames
        stamp = self.stamp(k) if stamp is None else stamp
        return audio_to_pointcloud2(frames, names or self.names, stamp, self.cfg.base_frame)

    def send(self, msg):
        self.pub_audio.publish(msg)

    def used(self, *slots):
        return all(self.ns(k) in self.estimates for k in slots)

    def idle(self):
        return self.value(SL, 'queue length') == '0'

    def set_params(self, node_name, **values):
        client = self.node.create_client(SetParameters, f'{node_name}/set_parameters')
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        response = call_service(client, req, self.spin_until)
        self.node.destroy_client(client)
        return response.results


@pytest.fixture(scope='module')
def rig(ros_env, tmp_path_factory):
    r = Rig(ros_env, tmp_path_factory.mktemp('reliability_nodes'))
    yield r
    r.close()
    print(r.logs())


# ------------------------------------------------------------------------------------------ audio
def _renamed(r, k):
    return [r.packet(k, names=['a', 'b', 'c', 'd'])]


def _one_unknown(r, k):
    return [r.packet(k, names=['mic_x' if n == 'robot_left' else n for n in r.names])]


def _duplicate_names(r, k):
    msg = r.packet(k)
    msg.fields[1].name = msg.fields[0].name
    return [msg]


def _extra_field(r, k):
    f = r.frames[k % 4]
    return [r.packet(k, names=r.names + ['spare'], frames=np.vstack([f, f[:1]]))]


def _missing_field(r, k):
    return [r.packet(k, names=r.names[:3], frames=r.frames[k % 4][:3])]


def _int16(r, k):
    msg = r.packet(k)
    for f in msg.fields:
        f.datatype = 4
    return [msg]


def _count2(r, k):
    msg = r.packet(k)
    msg.fields[1].count = 2
    return [msg]


def _width0(r, k):
    msg = r.packet(k)
    msg.width, msg.row_step, msg.data = 0, 0, b''
    return [msg]


def _huge_width(r, k):
    msg = r.packet(k)
    msg.width = 1 << 22
    msg.row_step = msg.width * msg.point_step
    return [msg]


def _truncated(r, k):
    msg = r.packet(k)
    msg.data = bytes(msg.data[:len(msg.data) // 2])
    return [msg]


def _channel(value):
    def make(r, k):
        f = r.frames[k % 4].copy()
        if value == 'clip':
            f[1] = np.clip(f[1] * 1e3, -1.0, 1.0)
        elif value == 'zero':
            f[1] = 0.0
        else:
            f[1, 50:80] = value
        return [r.packet(k, frames=f)]
    return make


def _backwards(r, k):
    return [r.packet(k, stamp=r.stamp(k) - 5.0)]


def _duplicate_stamp(r, k):
    return [r.packet(k - 1)]


# case: (make bad messages for slot k, slots the bad packet occupies, counter, delta, log phrase, bad used)
AUDIO_CASES = {
    'all field names wrong': (_renamed, 1, 'bad audio packets', 1, 'no field is a microphone', False),
    'one field name unknown': (_one_unknown, 1, 'unknown channel names', 1, 'fields not in the array', True),
    'duplicate field names': (_duplicate_names, 1, 'bad audio packets', 1, 'duplicate', False),
    'wrong count: extra field': (_extra_field, 1, 'unknown channel names', 1, 'spare', True),
    'wrong count: field missing': (_missing_field, 1, 'packets missing microphones', 1, None, True),
    'int16 fields': (_int16, 1, 'bad audio packets', 1, 'datatype', False),
    'field count 2': (_count2, 1, 'bad audio packets', 1, 'count', False),
    'width 0': (_width0, 0, 'bad audio packets', 1, 'width', False),
    'huge width': (_huge_width, 0, 'bad audio packets', 1, 'width', False),
    'truncated data': (_truncated, 1, 'bad audio packets', 1, 'truncated', False),
    'NaN samples': (_channel(np.nan), 1, 'unusable channels', 1, 'NaN/Inf', True),
    'Inf samples': (_channel(np.inf), 1, 'unusable channels', 1, 'NaN/Inf', True),
    'all-zero channel': (_channel('zero'), 1, 'unusable channels', 1, 'constant', True),
    'clipped channel': (_channel('clip'), 1, 'unusable channels', 1, 'clipped', True),
    'stamp backwards': (_backwards, 0, 'stamps backwards', 1, 'before the previous', False),
    'stamp repeated': (_duplicate_stamp, 0, 'duplicate stamps', 1, 'duplicate', False),
}


@pytest.mark.parametrize('case', list(AUDIO_CASES))
def test_bad_audio(rig, case):
    make, slots, counter, delta, phrase, bad_used = AUDIO_CASES[case]
    k = rig.take(2 + slots)
    rig.prepare(k, k + 2 + slots)
    before = rig.count(SL, counter)
    gaps = rig.count(SL, 'audio gaps')
    rig.send(rig.packet(k))
    rig.spin(0.05)
    for msg in make(rig, k + 1):
        rig.send(msg)
    after = k + 1 + slots
    rig.send(rig.packet(after))
    ok = rig.spin_until(lambda: rig.used(k, after) and rig.count(SL, counter) >= before + delta
                        and rig.idle(), 30.0)
    assert ok, (case, rig.diag.get(SL), rig.logs())
    rig.spin(0.3)
    assert rig.count(SL, counter) == before + delta, rig.diag[SL]
    # refused packets do not look like gaps of the stream
    assert rig.count(SL, 'audio gaps') == gaps, rig.diag[SL]
    if slots:
        assert rig.used(k + 1) == bad_used
    if phrase:
        assert phrase in rig.sl.log()
    assert rig.sl.running()


def test_gap_and_sample_rate_mismatch(rig):
    k = rig.take(12)
    rig.prepare(k, k + 12)
    gaps, missed = rig.count(SL, 'audio gaps'), rig.count(SL, 'packets missed (estimated)')
    rig.send(rig.packet(k))
    rig.send(rig.packet(k + 4))  # three packets lost upstream
    assert rig.spin_until(lambda: rig.used(k, k + 4) and rig.count(SL, 'audio gaps') == gaps + 1, 20.0)
    assert rig.count(SL, 'packets missed (estimated)') == missed + 3
    assert 'audio gap' in rig.sl.log()
    # stamps 3 % further apart than the samples say: a sample-rate mismatch over the 1 s window
    mism = rig.count(SL, 'sample rate mismatches')
    start = rig.stamp(k + 5)
    for j in range(7):
        rig.send(rig.packet(k + 5 + j, stamp=start + j * rig.T * 1.03))
    assert rig.spin_until(lambda: rig.count(SL, 'sample rate mismatches') > mism and rig.idle(), 20.0), \
        rig.diag[SL]
    measured = float(rig.value(SL, 'sample rate from stamps (Hz)'))
    assert measured < 0.99 * rig.cfg.sample_rate
    assert 'disagrees with the stamps' in rig.sl.log()
    rig.k = k + 20  # the skewed stamps ran past slot k+11: continue after a (counted) gap


# ------------------------------------------------------------------------------------------ odometry
def _odom_msg(r, t):
    return transform_to_odometry(r.world.base_transform(), 0.0, 0.0, r.cfg.world_frame, r.cfg.base_frame, t,
                                 ODOMETRY_POSE_VARIANCES)


def _odom_nan(r, t):
    m = _odom_msg(r, t)
    m.pose.pose.position.x = float('nan')
    return m


def _odom_quat(r, t):
    m = _odom_msg(r, t)
    q = m.pose.pose.orientation
    q.x, q.y, q.z, q.w = 2 * q.x, 2 * q.y, 2 * q.z, 2 * q.w + 0.5
    return m


def _odom_jump(r, t):
    m = _odom_msg(r, t)
    m.pose.pose.position.x += 40.0
    return m


ODOM_CASES = {'NaN position': (_odom_nan, 'bad odometry', 'not finite'),
              'non-unit quaternion': (_odom_quat, 'bad odometry', 'unit quaternion'),
              'jump': (_odom_jump, 'odometry jumps', 'odometry jump')}


@pytest.mark.parametrize('case', list(ODOM_CASES))
def test_bad_odometry(rig, case):
    make, counter, phrase = ODOM_CASES[case]
    k = rig.take(3)
    rig.prepare(k, k + 3)
    before = rig.count(SL, counter)
    rig.pub_odom.publish(make(rig, rig.stamp(k + 1) + 0.025))
    for j in range(3):
        rig.send(rig.packet(k + j))
    assert rig.spin_until(lambda: rig.used(k, k + 1, k + 2) and rig.count(SL, counter) == before + 1, 20.0), \
        rig.diag.get(SL)
    assert phrase in rig.sl.log()


def test_no_odometry_and_too_few_microphones(rig):
    """No odometry: robot microphones unknown; then the wireless ones go stale / are deleted: not used."""
    k = rig.take(2) + 3000  # far past any odometry (the buffer holds 30 s)
    rig.k = k + 40
    without = rig.count(SL, 'packets without odometry')
    rig.prepare(k, k + 2, odom=False)
    rig.send(rig.packet(k))
    rig.send(rig.packet(k + 1))
    # the two wireless microphones alone still make a pair
    assert rig.spin_until(lambda: rig.used(k, k + 1) and rig.idle(), 20.0), rig.diag.get(SL)
    assert rig.count(SL, 'packets without odometry') >= without + 2
    assert 'only two distinct microphone positions' in rig.value(SL, 'geometry')
    # 3 s later the sightings are older than mic_timeout (2 s): fewer than two known microphones
    not_used = rig.count(SL, 'packets not used')
    late = k + int(np.ceil(3.0 / rig.T))
    rig.send(rig.packet(late))
    assert rig.spin_until(lambda: rig.count(SL, 'packets not used') == not_used + 1 and rig.idle(), 20.0)
    assert not rig.used(late)
    assert rig.count(SL, 'not used: too few microphones with known positions') >= 1, rig.diag[SL]
    assert 'too few microphones' in rig.value(SL, 'last reason not used')
    assert 'nothing is resolvable' in rig.value(SL, 'geometry')
    # a fresh sighting, then the microphones' DELETE: lost from the DELETE's stamp on
    rig.microphones(rig.stamp(late + 1) - 0.05)
    rig.send(rig.packet(late + 1))
    assert rig.spin_until(lambda: rig.used(late + 1), 20.0)
    lost = rig.count(SL, 'microphones lost')
    gone = rig.stamp(late + 2) - 0.05
    dele = microphones_marker_array([], rig.cfg.world_frame,
                                    lost=[(w.channel, gone) for w in rig.world.scenario.wireless])
    rig.pub_mics.publish(dele)
    rig.spin(0.2)
    rig.send(rig.packet(late + 2))
    assert rig.spin_until(lambda: rig.count(SL, 'packets not used') == not_used + 2
                          and rig.count(SL, 'microphones lost') == lost + 2, 20.0), rig.diag[SL]
    assert not rig.used(late + 2)


# ------------------------------------------------------------------------------------------ geometry
def _geometry_positions(r, kind):
    base = r.world.base_transform()
    left = base.apply(next(m.position for m in r.cfg.microphones if m.name == 'robot_left'))
    right = base.apply(next(m.position for m in r.cfg.microphones if m.name == 'robot_right'))
    axis = right - left
    if kind == 'coincident':
        return {'wireless_a': left + [0.0, 0.0, 0.0002], 'wireless_b': left + [0.5, 0.3, 0.4]}
    if kind == 'collinear':
        return {'wireless_a': left + 3.0 * axis, 'wireless_b': left - 2.0 * axis}
    if kind == 'coplanar':
        side = np.cross(axis, [0.0, 0.0, 1.0])
        return {'wireless_a': left + 4.0 * side, 'wireless_b': left - 3.0 * side + axis}
    if kind == 'outside':
        return {'wireless_a': np.array([10.0, 0.0, 1.0]), 'wireless_b': left + [0.5, 0.3, 0.4]}
    return {w.name: w.position for w in r.world.scenario.wireless}


GEOMETRY_CASES = {'coincident': ('at the same place', 'coincident microphone pairs'),
                  'collinear': ('collinear', None), 'coplanar': ('coplanar', None),
                  'outside': ('outside the grid', 'microphones outside the grid'),
                  'spread': ('3D positions are resolvable', None)}


@pytest.mark.parametrize('kind', list(GEOMETRY_CASES))
def test_geometry_report(rig, kind):
    phrase, counter = GEOMETRY_CASES[kind]
    k = rig.take(1)
    rig.prepare(k, k + 1, mics=False)
    rig.microphones(rig.stamp(k) - 0.05, _geometry_positions(rig, kind))
    rig.spin(0.1)
    before = rig.count(SL, counter) if counter else 0
    processed = rig.count(SL, 'packets used') + rig.count(SL, 'packets not used')
    rig.send(rig.packet(k))
    assert rig.spin_until(lambda: rig.count(SL, 'packets used') + rig.count(SL, 'packets not used')
                          > processed and rig.idle(), 20.0)
    rig.spin(0.3)
    assert phrase in rig.value(SL, 'geometry'), rig.value(SL, 'geometry')
    assert phrase in rig.sl.log()
    if counter:
        assert rig.count(SL, counter) == before + 1


# ------------------------------------------------------------------------------------------ images
def _image(r, t, gray=None):
    pixels = r.world.render_image().gray if gray is None else gray
    return pixels_to_image(pixels, 'mono8', r.cfg.camera.frame, t)


def _marker_patch(marker_id, side):
    import cv2
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, 'DICT_4X4_50'))
    fn = getattr(cv2.aruco, 'generateImageMarker', None) or cv2.aruco.drawMarker
    m = fn(d, marker_id, side)
    return np.pad(m, side // 4, constant_values=255)


def _with_markers(r, ids):
    gray = r.world.render_image().gray.copy()
    side = 100
    for j, mid in enumerate(ids):
        patch = _marker_patch(mid, side)
        y, x = 20, 300 + j * (patch.shape[1] + 10)
        gray[y:y + patch.shape[0], x:x + patch.shape[1]] = patch
    return gray


def _bad_encoding(r, t):
    m = _image(r, t)
    m.encoding = '32FC7'
    return [m]


def _zero_size(r, t):
    m = _image(r, t)
    m.width, m.height, m.step, m.data = 0, 0, 0, b''
    return [m]


def _wrong_step(r, t):
    m = _image(r, t)
    m.step = m.width - 7
    return [m]


def _truncated_image(r, t):
    m = _image(r, t)
    m.data = bytes(m.data[:len(m.data) // 3])
    return [m]


def _zero_k(r, t):
    info = camera_to_camera_info(r.world.camera, t)
    info.k = [0.0] * 9
    return [info, _image(r, t + 0.01)]


def _unknown_model(r, t):
    info = camera_to_camera_info(r.world.camera, t)
    info.distortion_model = 'fisheye_of_the_future'
    info.d = [0.1, 0.2, 0.3]
    return [info, _image(r, t + 0.01)]


def _unknown_id(r, t):
    return [_image(r, t, _with_markers(r, [21]))]


def _duplicate_id(r, t):
    mid = next(m.fiducial_id for m in r.cfg.microphones if m.mount == 'fiducial')
    return [_image(r, t, _with_markers(r, [mid]))]


# case: (bad messages at stamp t, counter, log phrase)
IMAGE_CASES = {
    'unknown encoding': (_bad_encoding, 'bad images', '32FC7'),
    'zero size': (_zero_size, 'bad images', 'image refused'),
    'wrong step': (_wrong_step, 'bad images', 'step'),
    'truncated image': (_truncated_image, 'bad images', 'image refused'),
    'camera_info all-zero K': (_zero_k, 'bad camera_info', 'camera_info refused'),
    'unknown distortion model': (_unknown_model, 'bad camera_info', 'fisheye_of_the_future'),
    'unknown marker id': (_unknown_id, 'unknown marker ids', 'not in the array file'),
    'duplicate marker id': (_duplicate_id, 'duplicate marker ids', 'more than once'),
}


def _seen(r, t):
    ns = time_to_ns(seconds_to_time(t))
    return {m.text for a in r.cam_arrays for m in a.markers
            if m.action == Marker.ADD and time_to_ns(m.header.stamp) == ns}


def _ensure_camera_info(r):
    if getattr(r, '_info_sent', False):
        return
    r.pub_info.publish(camera_to_camera_info(r.world.camera, r.image_t - 0.1))
    r._info_sent = True
    r.spin(0.2)


@pytest.mark.parametrize('case', list(IMAGE_CASES))
def test_bad_images(rig, case):
    make, counter, phrase = IMAGE_CASES[case]
    t = rig.image_t
    rig.image_t += 1.0
    rig.odom(t - 0.5, t + 1.0, pub=rig.pub_cam_odom)
    _ensure_camera_info(rig)
    before = rig.count(ML, counter)
    all_mics = {w.name for w in rig.world.scenario.wireless}
    rig.pub_img.publish(_image(rig, t))
    for m in make(rig, t + 0.3):
        (rig.pub_info if isinstance(m, CameraInfo) else rig.pub_img).publish(m)
    rig.pub_img.publish(_image(rig, t + 0.6))
    ok = rig.spin_until(lambda: _seen(rig, t) == all_mics and _seen(rig, t + 0.6) == all_mics
                        and rig.count(ML, counter) == before + 1, 30.0)
    assert ok, (case, sorted(rig.diag[ML].items()), rig.logs())
    assert phrase in rig.ml.log()
    if counter == 'bad images':
        assert not _seen(rig, t + 0.3)
    assert rig.ml.running()


def test_images_that_waited_longer_than_max_image_lag_are_skipped_and_counted(rig):
    """A camera faster than the processing: with max_image_lag the lag stays bounded, the newest is used."""
    t = rig.image_t
    rig.image_t += 10.0
    _ensure_camera_info(rig)
    # still markers cost a few ms an image (the static-track shortcut), about what publishing one takes
    # here, so a burst alone may never build a backlog (a 5 ms lag was not reached once, a 20 ms one once).
    # So the burst comes before its odometry: the first image waits for it (odom_wait), the others queue
    # behind it, and once the odometry is there every waiting image but the newest is older than the lag.
    assert rig.set_params('/cam/' + ML, max_image_lag=0.005)[0].successful
    try:
        before = rig.count(ML, 'images skipped (stale)')
        gray = rig.world.render_image().gray
        n = 40   # a burst of 40 images within about 0.1 s
        for i in range(n):
            rig.pub_img.publish(_image(rig, t + 0.1 * i, gray))
            rig.spin(0.001)
        rig.odom(t - 0.5, t + 5.0, pub=rig.pub_cam_odom)
        all_mics = {w.name for w in rig.world.scenario.wireless}
        last = t + 0.1 * (n - 1)
        ok = rig.spin_until(lambda: _seen(rig, last) == all_mics
                            and rig.count(ML, 'images skipped (stale)') > before, 30.0)
        # which of the two conditions failed first, then the diagnostics and logs
        assert ok, ({'newest image saw': sorted(_seen(rig, last)), 'of': sorted(all_mics),
                     'skipped (stale) since the burst': rig.count(ML, 'images skipped (stale)') - before},
                    sorted(rig.diag[ML].items()), rig.logs())

        def tally():
            return (sum(bool(_seen(rig, t + 0.1 * i)) for i in range(n)),
                    rig.count(ML, 'images skipped (stale)') - before)

        # every image is either processed or counted as skipped (the counter comes with the next
        # /diagnostics, which may follow the newest image's microphones); the first and newest are processed
        rig.spin_until(lambda: sum(tally()) == n, 5.0)
        processed, skipped = tally()
        assert processed + skipped == n, (processed, skipped)
        assert skipped > 0 and _seen(rig, t) == all_mics
        assert 'max_image_lag' in rig.ml.log()
        assert rig.ml.running()
    finally:
        assert rig.set_params('/cam/' + ML, max_image_lag=0.0)[0].successful


def test_camera_stops_microphones_leave(rig):
    t = rig.image_t
    rig.image_t += 10.0
    rig.odom(t - 0.5, t + 0.5, pub=rig.pub_cam_odom)
    _ensure_camera_info(rig)
    rig.pub_img.publish(_image(rig, t))
    all_mics = {w.name for w in rig.world.scenario.wireless}
    assert rig.spin_until(lambda: _seen(rig, t) == all_mics, 20.0)
    lost = rig.count(ML, 'microphones lost')
    # no more images; odometry goes on past mic_timeout (2 s)
    rig.odom(t + 0.5, t + 3.5, pub=rig.pub_cam_odom)

    def deleted():
        return {m.text for a in rig.cam_arrays for m in a.markers if m.action == Marker.DELETE
                and time_to_seconds(m.header.stamp) > t}

    assert rig.spin_until(lambda: deleted() == all_mics and rig.count(ML, 'microphones lost') > lost,
                          20.0), (rig.diag.get(ML), deleted())


def test_camera_stops_fusion_counts_packets_with_too_few_microphones(rig):
    """mic_localizer -> a second fusion node without odometry (only the wireless pair); the camera stops."""
    fusion = rig.start(SL, {'odom_wait': 0.0, 'mic_wait': 5.0, 'diagnostics_period': 0.2,
                            'warning_period': 0.0, 'evidence_period': 100.0, 'extraction.period': 0.0},
                       ns='/cam',
                       args=['-r', '__node:=fusion_cam', '-r', 'odom:=/cam/no_odom'])

    def count_of(k):
        return rig.count('fusion_cam', k)

    try:
        pub_audio = rig.node.create_publisher(PointCloud2, '/cam/audio', RELIABLE)
        estimates = set()
        rig.node.create_subscription(PointStamped, '/cam/source', lambda m: estimates.add(
            time_to_ns(m.header.stamp)), RELIABLE)
        assert rig.spin_until(lambda: 'fusion_cam' in rig.diag and pub_audio.get_subscription_count() > 0,
                              40.0), fusion.log()
        # the fusion node must be subscribed to the mic_localizer's sightings before the images go out
        # (the rig's own subscription is the other one), or the first image's sightings never reach it
        assert rig.spin_until(lambda: rig.node.count_subscribers('/cam/microphones') >= 2
                              and rig.node.count_subscribers('/cam/microphones_progress') >= 1, 40.0)
        t = rig.image_t
        rig.image_t += 20.0
        rig.odom(t - 1.5, t + 1.2, pub=rig.pub_cam_odom)
        _ensure_camera_info(rig)
        all_mics = {w.name for w in rig.world.scenario.wireless}
        # the rig's view of the graph is not the fusion node's, and a matched graph is not a matched
        # reader (CI once lost all four images' sightings this way): warm-up images before t, until
        # their sightings have reached the fusion node and it sees the progress publisher
        warm = 0
        while not (count_of('microphone observations') > 0
                   and count_of('image progress publishers') >= 1):
            assert warm < 8, (sorted(rig.diag['fusion_cam'].items()), fusion.log())
            rig.pub_img.publish(_image(rig, t - 0.9 + 0.1 * warm))
            warm += 1
            rig.spin_until(lambda: count_of('microphone observations') > 0
                           and count_of('image progress publishers') >= 1, 5.0)
        for j in range(4):  # images at 3 Hz for 1 s, audio over the same second
            rig.pub_img.publish(_image(rig, t + j / 3.0))
        assert rig.spin_until(lambda: _seen(rig, t + 1.0) == all_mics, 30.0)
        # the audio follows at once: the fusion node holds each packet until the progress of the images
        # before it and the microphones that progress promises have arrived (test_source_localizer_progress)
        n_live = int(1.0 / rig.T)
        n_total = int(5.0 / rig.T)

        def send(j):
            pub_audio.publish(rig.packet(j, stamp=t + j * rig.T))

        for j in range(n_live):
            send(j)
        live = {time_to_ns(seconds_to_time(t + j * rig.T)) for j in range(n_live)}
        assert rig.spin_until(lambda: live <= estimates, 30.0), fusion.log()
        # the camera stops; odometry and audio go on for 4 s more
        rig.odom(t + 1.2, t + 6.0, pub=rig.pub_cam_odom)
        for j in range(n_live, n_total):
            send(j)

        def deleted():
            return {m.text for a in rig.cam_arrays for m in a.markers if m.action == Marker.DELETE
                    and time_to_seconds(m.header.stamp) > t}

        key = 'not used: too few microphones with known positions'

        assert rig.spin_until(lambda: deleted() == all_mics and count_of('microphones lost') == 2
                              and rig.value('fusion_cam', 'queue length') == '0'
                              and count_of('packets used') + count_of('packets not used') == n_total, 40.0), \
            (sorted(rig.diag['fusion_cam'].items()), deleted(), fusion.log())
        # robot microphones unknown (no odometry) and the wireless ones stale (last image at t + 1 s,
        # mic_timeout 2 s) or deleted: counted, not used
        late = sum(1 for j in range(n_total) if j * rig.T > 3.0)
        assert late >= 5 and count_of(key) == late, rig.diag['fusion_cam']
        assert rig.count('fusion_cam', 'packets not used') == rig.count('fusion_cam', key)
        assert rig.count('fusion_cam', 'packets without odometry') == n_total
        assert fusion.running()
    finally:
        fusion.stop()


# ------------------------------------------------------------------------------------------ parameters
SET_CASES = [
    (SL, {'mic_timeout': -1.0}, False), (SL, {'mic_timeout': float('nan')}, False),
    (SL, {'evidence_intensity': 'bogus'}, False), (SL, {'queue_size': 0}, False),
    (SL, {'odom_tolerance': 0.5}, False), (SL, {'persist_path': '/tmp/elsewhere.npz'}, False),
    (SL, {'mic_timeout': 'two'}, False), (SL, {'mic_timeout': 2.5}, True),
    (ML, {'queue_size': 0}, False), (ML, {'detector.camera_gamma': 2.2}, False),
    (SL, {'likelihood.band_low_hz': 100.0}, False), (ML, {'tracker.gate_sigma': 3.0}, False),
    (ML, {'odom_wait': -1.0}, False),
    (ML, {'odom_wait': 1.5}, True), (ML, {'warning_period': -1.0}, False),
    (ML, {'max_image_lag': -0.5}, False), (ML, {'max_image_lag': float('nan')}, False),
    ('simulator', {'end_delay': -1.0}, False), ('simulator', {'cmd_vel_timeout': 0.0}, False),
    ('simulator', {'rate_factor': 2.0}, False), ('simulator', {'end_delay': 2.0}, True),
    ('audio_capture', {'queue_size': 10}, False), ('audio_capture', {'sample_rate': -1.0}, False),
]
NAMESPACE = {SL: '', ML: '/cam', 'simulator': '/simx', 'audio_capture': '/capx'}


def test_parameter_sets(rig):
    others = [rig.start('simulator', {'run_tour': False, 'wait_for_subscribers': 0.0, 'image_rate': 0.2},
                        ns='/simx'),
              rig.start('audio_capture', {'device': 'no_such_device'}, ns='/capx')]
    try:
        for node_name, values, ok in SET_CASES:
            results = rig.set_params(f'{NAMESPACE[node_name]}/{node_name}'.lstrip('/'), **values)
            assert len(results) == 1
            assert results[0].successful == ok, (node_name, values, results[0].reason)
            if not ok:
                assert results[0].reason, (node_name, values)
        assert all(p.running() for p in others)
    finally:
        for p in others:
            p.stop()
    rig.set_params(SL, mic_timeout=2.0)
    rig.set_params('cam/' + ML, odom_wait=ML_ODOM_WAIT)


def test_slow_consumer_reports_queue_drops(rig):
    assert rig.set_params(SL, queue_size=1)[0].successful
    drops, gaps = rig.count(SL, 'queue drops'), rig.count(SL, 'audio gaps')
    # a burst arrives faster than packets are fused, but how much faster depends on the machine's load:
    # up to 3 bursts, each ending with its newest packet used
    for _ in range(3):
        k = rig.take(60)
        rig.prepare(k, k + 60)
        burst = [rig.packet(k + j) for j in range(60)]   # built first, then sent back to back
        for msg in burst:
            rig.send(msg)
        assert rig.spin_until(lambda: rig.used(k + 59) and rig.idle(), 40.0), rig.diag.get(SL)
        rig.spin(0.5)  # the diagnostics after the burst
        if rig.count(SL, 'queue drops') > drops:
            break
    assert rig.count(SL, 'queue drops') > drops, rig.diag.get(SL)
    assert rig.set_params(SL, queue_size=LIVE_PACKET_QUEUE)[0].successful
    assert any('queue wait' in key for key in rig.diag[SL]), rig.diag[SL]
    assert 'cannot keep up' in rig.sl.log()
    assert rig.count(SL, 'audio gaps') == gaps  # queue drops are not gaps of the stream


# ------------------------------------------------------------------------------------------ start-up refusals
def _big_grid_file(tmp):
    data = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    data['grid']['resolution'] = 0.002
    path = tmp / 'huge_grid.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def _bad_ego_noise_file(tmp):
    data = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    data['ego_noise'] = [[-0.2, 0.0]]
    path = tmp / 'bad_ego_noise.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_invalid_start_up_values_exit_2(rig, tmp_path):
    cases = [
        (SL, {'mic_timeout': -1.0}, 'mic_timeout'),
        (SL, {'evidence_intensity': 'bogus'}, 'evidence_intensity'),
        (SL, {'queue_size': 'many'}, 'queue_size'),
        (SL, {'array_file': str(_big_grid_file(tmp_path))}, 'needs'),
        (ML, {'detector.camera_gamma': 9.0}, 'detector.camera_gamma'),
        (SL, {'likelihood.n_delays': 1}, 'likelihood.n_delays'),
        (SL, {'refinement.image_weight': -1.0}, 'refinement.image_weight'),
        (SL, {'air.use_temperature': True, 'air.temperature': 80.0}, 'air.temperature'),
        (SL, {'likelihood.ego_notch': -1.0}, 'likelihood.ego_notch'),
        (SL, {'array_file': str(_bad_ego_noise_file(tmp_path))}, 'ego_noise[0]'),
        (ML, {'array_file': str(tmp_path / 'missing.yaml')}, 'missing.yaml'),
        ('simulator', {'rate_factor': -1.0}, 'rate_factor'),
        ('audio_capture', {'sample_rate': -5.0}, 'sample_rate'),
    ]
    procs = [(NodeProcess(name, [str(installed_exe(name)), '--ros-args', '-r', f'__ns:=/refused{i}',
                                 *sum((['-p', f'{k}:={format_param(v)}'] for k, v in params.items()), [])],
                          rig.env, tmp_path / f'refused{i}.log'), phrase)
             for i, (name, params, phrase) in enumerate(cases)]
    try:
        for p, phrase in procs:
            code = p.wait(60)
            assert code == 2, (p.argv, code, p.log())
            assert phrase in p.log(), (p.argv, p.log())
            assert 'Traceback' not in p.log(), p.log()
    finally:
        for p, _ in procs:
            p.stop()
    big = procs[3][0].log()
    assert 'GB' in big and 'coarser resolution' in big


# ------------------------------------------------------------------------------------------ persistence
def _restart_sl(rig):
    assert rig.sl.stop() == 0, rig.sl.log()
    # the old node's last diagnostics can still be in flight: take them in before forgetting its values,
    # or they pass for the new node's (CI once read the old 'persistence' value after a restart)
    rig.spin(0.5)
    rig.diag.pop(SL, None)
    rig.sl = rig.start(SL, {'persist_path': str(rig.persist), 'persist_period': 0.5,
                            'diagnostics_period': 0.2, 'evidence_period': 100.0, 'rate_window': 1.0,
                            'warning_period': 0.0})
    assert rig.spin_until(lambda: SL in rig.diag and rig.pub_audio.get_subscription_count() > 0, 40.0), \
        rig.sl.log()
    rig.spin(0.5)  # the driver's publishers reach the new subscriptions
    # the grid is restored when the first pose fixes the world frame
    rig.odom(rig.stamp(rig.k) - 0.3, rig.stamp(rig.k) - 0.29)
    # a new node has received no audio: values with packets counted are a late message of the old one
    assert rig.spin_until(lambda: rig.value(SL, 'persistence') is not None
                          and rig.value(SL, 'audio packets received') in (None, '0'), 20.0), rig.diag.get(SL)


def test_persistence_reload_and_corrupt_file(rig):
    k = rig.take(3)
    rig.prepare(k, k + 3)
    # restored (here: no file yet) when the first pose fixed the world frame
    assert rig.spin_until(lambda: rig.value(SL, 'persistence') == 'absent', 20.0), rig.diag.get(SL)
    for j in range(3):
        rig.send(rig.packet(k + j))
    assert rig.spin_until(lambda: rig.used(k + 2) and rig.idle(), 20.0)
    rig.spin(0.3)
    n = int(rig.value(SL, 'evidence updates'))
    assert n >= 3
    saves = {key: v for key, v in rig.diag.get(SL, {}).items() if 'save' in key or 'persist' in key}
    old_log = rig.sl.log()[-2000:]
    _restart_sl(rig)
    assert rig.value(SL, 'persistence') == 'loaded', (saves, rig.persist.exists(), old_log, rig.diag[SL])
    assert int(rig.value(SL, 'evidence updates')) == n
    k = rig.take(1)
    rig.prepare(k, k + 1)
    rig.send(rig.packet(k))
    assert rig.spin_until(lambda: rig.value(SL, 'evidence updates') == str(n + 1), 20.0), rig.diag[SL]
    # a corrupt file: reported, set aside, not used; the node runs from an empty grid
    assert rig.sl.stop() == 0
    raw = bytearray(rig.persist.read_bytes())
    raw[len(raw) // 2:len(raw) // 2 + 64] = bytes(64)
    rig.persist.write_bytes(bytes(raw))
    _restart_sl(rig)
    assert rig.value(SL, 'persistence') == 'corrupt', rig.diag[SL]
    assert rig.count(SL, 'saved grid refused') == 1
    assert list(rig.persist.parent.glob('evidence.npz.corrupt-*'))
    assert 'refused (corrupt)' in rig.sl.log()
    k = rig.take(1)
    rig.prepare(k, k + 1)
    rig.send(rig.packet(k))
    assert rig.spin_until(lambda: rig.used(k) and rig.value(SL, 'evidence updates') == '1', 20.0), \
        rig.diag[SL]
    assert rig.spin_until(lambda: rig.persist.exists(), 10.0)
