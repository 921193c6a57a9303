# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Fuzz the message -> array conversions with hypothesis: only the documented error classes may escape.

Targets (each gets an equal share of the time, round robin in rounds of ``--examples`` examples):

- ``audio_packet.decode_packet`` on arbitrary field lists, byte strings and sizes, and on valid packets
  with one mutation; ``ros.codecs.audio.pointcloud2_to_audio`` on real ``sensor_msgs/PointCloud2``;
- ``image_encoding.decode_image`` on arbitrary sizes/steps/encodings/bytes and
  ``ros.codecs.image.image_to_gray`` on real ``sensor_msgs/Image``;
- ``camera_model.CameraModel.from_camera_info`` on dicts and, through ``camera_info_to_dict``, on real
  ``sensor_msgs/CameraInfo``;
- ``array_config.parse_array_config`` on mutations of the default array description;
- seeded random mutations of valid audio, image, camera_info and odometry messages (``mutated_*``);
- ``ros.codecs``: ``odometry.odometry_to_transform`` (``nav_msgs/Odometry``), ``marker_array_to_microphones``
  (``visualization_msgs/MarkerArray``), ``cloud_fields`` (audio clouds and mutated ``evidence_grid``
  clouds), ``seconds_to_time`` /
  ``ns_to_time``.

Allowed: ``AudioPacketError``, ``ImageEncodingError``, ``CameraModelError``, ``ArrayConfigError``,
``ConversionError`` (all ``ValueError`` subclasses the nodes catch).  Anything else is a bug: it is
printed with the (shrunk) input and the exit status is 1.

Usage: ``python bench/fuzz_conversions.py [--minutes 3 | --seconds 20] [--examples 200] [--seed N]``.
Prints examples/s per target and the counts of accepted inputs and of each documented error.  No rclpy
node is created (message classes only), so no DDS traffic.
"""

import argparse
from collections import Counter
import copy
import math
from pathlib import Path
import sys
import time
import traceback
import warnings

from hypothesis import HealthCheck, given, settings, strategies as st
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_line import machine_line  # noqa: E402

from builtin_interfaces.msg import Time  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from dynarray_ros.audio.audio_packet import (AudioPacketError, decode_packet, FieldSpec,  # noqa: E402
                                             pack_packet)
from dynarray_ros.core import array_config  # noqa: E402
from dynarray_ros.core.array_config import (ArrayConfigError, ArrayConfigWarning,  # noqa: E402
                                            parse_array_config)
from dynarray_ros.ros.codecs.audio import audio_to_pointcloud2, pointcloud2_to_audio  # noqa: E402
from dynarray_ros.ros.codecs.camera_info import camera_info_to_dict  # noqa: E402
from dynarray_ros.ros.codecs.evidence_grid import cloud_fields, evidence_cloud  # noqa: E402
from dynarray_ros.ros.codecs.image import image_to_gray  # noqa: E402
from dynarray_ros.ros.codecs.microphones import marker_array_to_microphones  # noqa: E402
from dynarray_ros.ros.codecs.odometry import odometry_to_transform  # noqa: E402
from dynarray_ros.ros.codecs.stamps import (  # noqa: E402
    ConversionError, ns_to_time, seconds_to_time, time_to_seconds)
from dynarray_ros.vision.camera_model import CameraModel, CameraModelError  # noqa: E402
from dynarray_ros.vision.image_encoding import (decode_image, encode_image, ENCODINGS,  # noqa: E402
                                                ImageEncodingError)

DOCUMENTED = (AudioPacketError, ImageEncodingError, CameraModelError, ArrayConfigError, ConversionError)
NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b', 'x', '', 'intensity']
U32 = 2 ** 32 - 1

# ------------------------------------------------------------------------------------------ strategies
floats_any = st.floats(allow_nan=True, allow_infinity=True, width=64)
small_int = st.one_of(st.integers(-4, 70), st.sampled_from([0, 1, 2 ** 20, 2 ** 31 - 1, 2 ** 31, -2 ** 31]))
u32 = st.one_of(st.integers(0, 70), st.sampled_from([0, 1, 2 ** 16, 2 ** 20 + 1, 2 ** 31, U32]))


@st.composite
def field_lists(draw, as_msg=False):
    n = draw(st.integers(0, 6))
    out = []
    for i in range(n):
        name = draw(st.one_of(st.sampled_from(NAMES), st.text(max_size=6)))
        offset = draw(st.one_of(st.just(4 * i), st.integers(0, 40) if as_msg else small_int))
        datatype = draw(st.one_of(st.just(7), st.integers(0, 9) if as_msg else small_int))
        count = draw(st.one_of(st.just(1), st.integers(0, 3) if as_msg else small_int))
        out.append((name, offset, datatype, count))
    return out


@st.composite
def valid_packet(draw):
    n_ch = draw(st.integers(1, 4))
    n = draw(st.integers(1, 64))
    names = draw(st.lists(st.sampled_from(NAMES[:5] + ['c5', 'c6']), min_size=n_ch, max_size=n_ch,
                          unique=True))
    kind = draw(st.sampled_from(['normal', 'nan', 'zero', 'clip']))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    frames = rng.normal(scale=0.3, size=(n_ch, n)).astype(np.float32)
    if kind == 'nan':
        frames[0, rng.integers(n)] = np.nan
    elif kind == 'zero':
        frames[-1] = 0
    elif kind == 'clip':
        frames = np.clip(frames * 10, -1, 1)
    fields, data, step = pack_packet(frames, names)
    return fields, data, n, step


def mutate_packet(draw, fields, data, n, step):
    """One mutation of a valid packet's values; returns decode_packet's positional arguments."""
    args = {'fields': list(fields), 'data': data, 'width': n, 'height': 1, 'point_step': step,
            'row_step': step * n, 'is_bigendian': False}
    what = draw(st.sampled_from(['none', 'width', 'height', 'point_step', 'row_step', 'truncate', 'extend',
                                 'bigendian', 'field_type', 'field_offset', 'field_name', 'dup', 'drop']))
    if what in ('width', 'height', 'point_step', 'row_step'):
        args[what] = draw(small_int)
    elif what == 'truncate':
        args['data'] = data[:draw(st.integers(0, max(0, len(data) - 1)))]
    elif what == 'extend':
        args['data'] = data + draw(st.binary(min_size=1, max_size=16))
    elif what == 'bigendian':
        args['is_bigendian'] = True
    elif what in ('field_type', 'field_offset', 'field_name', 'dup', 'drop') and args['fields']:
        i = draw(st.integers(0, len(args['fields']) - 1))
        f = args['fields'][i]
        if what == 'field_type':
            args['fields'][i] = FieldSpec(f.name, f.offset, draw(small_int), f.count)
        elif what == 'field_offset':
            args['fields'][i] = FieldSpec(f.name, draw(small_int), f.datatype, f.count)
        elif what == 'field_name':
            args['fields'][i] = FieldSpec(draw(st.text(max_size=4)), f.offset, f.datatype, f.count)
        elif what == 'dup':
            args['fields'].append(f)
        else:
            del args['fields'][i]
    return args


# ------------------------------------------------------------------------------------------ targets
class Stats:
    def __init__(self):
        self.examples = Counter()   # hypothesis examples per target
        self.seconds = Counter()    # wall time per target
        self.outcomes = {}          # per converter: Counter of 'accepted' / documented error class
        self.bugs = []

    def record(self, converter, outcome):
        self.outcomes.setdefault(converter, Counter())[outcome] += 1


STATS = Stats()


#: bugs found by this fuzzer in modules this bench may not change, reported to their owners: counted and
#: printed on every run (``known bugs``) instead of failing it; anything else fails the run
KNOWN_BUGS = {}  # every escape found so far is fixed


def call(target, fn, *args, **kwargs):
    """Run ``fn``; documented errors are counted, anything else propagates (a bug)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', ArrayConfigWarning)
            result = fn(*args, **kwargs)
    except DOCUMENTED as exc:
        STATS.record(target, type(exc).__name__)
        return None
    except Exception as exc:  # noqa: BLE001 - only the known signatures are swallowed
        key = (target, type(exc).__name__, str(exc))
        if key in KNOWN_BUGS:
            STATS.record(target, 'KNOWN BUG ' + type(exc).__name__)
            return None
        raise
    STATS.record(target, 'accepted')
    return result


def t_decode_packet_raw(data):
    fields = [FieldSpec(*f) for f in data.draw(field_lists())]
    payload = data.draw(st.binary(max_size=256))
    args = [fields, payload, data.draw(small_int), data.draw(small_int), data.draw(small_int),
            data.draw(small_int), data.draw(st.booleans())]
    expected = data.draw(st.one_of(st.none(), st.lists(st.sampled_from(NAMES), max_size=4)))
    pkt = call('decode_packet', decode_packet, *args, expected_names=expected)
    if pkt is not None:
        pkt.problems()
        assert pkt.frames.shape == (len(pkt.names), args[2])


def t_decode_packet_mutated(data):
    args = mutate_packet(data.draw, *data.draw(valid_packet()))
    expected = data.draw(st.one_of(st.none(), st.lists(st.sampled_from(NAMES), max_size=4)))
    pkt = call('decode_packet', decode_packet, **args, expected_names=expected)
    if pkt is not None:
        pkt.usable
        pkt.problems()


def t_pointcloud2_to_audio(data):
    base = data.draw(st.booleans())
    if base:
        fields, payload, n, step = data.draw(valid_packet())
        fields = [(f.name, f.offset, f.datatype, f.count) for f in fields]
        width, row_step = n, n * step
    else:
        fields = data.draw(field_lists(as_msg=True))
        payload = data.draw(st.binary(max_size=256))
        width, step, row_step = data.draw(u32), data.draw(u32), data.draw(u32)
    msg = PointCloud2(height=data.draw(st.sampled_from([1, 1, 1, 0, 2])), width=width, point_step=step,
                      row_step=row_step, is_bigendian=data.draw(st.booleans()), is_dense=True)
    msg.fields = [PointField(name=n, offset=max(0, o), datatype=max(0, min(255, d)), count=max(0, c))
                  for n, o, d, c in fields]
    msg.data = payload
    expected = data.draw(st.one_of(st.none(), st.lists(st.sampled_from(NAMES), max_size=4)))
    call('pointcloud2_to_audio', pointcloud2_to_audio, msg, expected)
    # the field names come from the calling code (x, y, z[, intensity]), not from the message
    call('cloud_fields', cloud_fields, msg, data.draw(st.sampled_from([('x', 'y', 'z'),
                                                                       ('x', 'y', 'z', 'intensity')])))


def t_cloud_fields(data):
    """Read back an ``evidence_grid``-style cloud (x, y, z, intensity) after one mutation."""
    n = data.draw(st.integers(0, 20))
    rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 32 - 1)))
    msg = evidence_cloud(rng.normal(size=(n, 3)), rng.random(n), 'odom', 0)
    what = data.draw(st.sampled_from(['none', 'width', 'height', 'point_step', 'truncate', 'datatype',
                                      'offset', 'drop', 'bigendian']))
    if what in ('width', 'height', 'point_step'):
        setattr(msg, what, data.draw(u32))
    elif what == 'truncate':
        msg.data = bytes(msg.data)[:data.draw(st.integers(0, max(0, len(msg.data))))]
    elif what in ('datatype', 'offset', 'drop') and msg.fields:
        fields = list(msg.fields)
        i = data.draw(st.integers(0, len(fields) - 1))
        if what == 'drop':
            del fields[i]
        elif what == 'datatype':
            fields[i].datatype = data.draw(st.integers(0, 9))
        else:
            fields[i].offset = data.draw(st.integers(0, 40))
        msg.fields = fields
    elif what == 'bigendian':
        msg.is_bigendian = True
    out = call('cloud_fields', cloud_fields, msg, ('x', 'y', 'z', 'intensity'))
    if out is not None:
        assert out.shape == (msg.width * msg.height, 4)


ENC = list(ENCODINGS) + ['BGR8', 'mono12', '16UC1', '', 'yuv422', 'bayer_rggb16', '32FC1']


def t_decode_image(data):
    enc = data.draw(st.sampled_from(ENC))
    w, h = data.draw(st.integers(-2, 24)), data.draw(st.integers(-2, 24))
    ch, depth = ENCODINGS.get(enc, (1, 1))
    exact = max(0, w) * ch * depth
    step = data.draw(st.one_of(st.just(exact), st.just(exact + 3), small_int))
    size = data.draw(st.one_of(st.just(max(0, step) * max(0, h)), st.integers(0, 2048)))
    if size > 1 << 16:
        size = data.draw(st.integers(0, 2048))   # a huge step with little data: the reader must refuse it
    payload = bytes(data.draw(st.binary(min_size=min(size, 64), max_size=min(size, 64)))) * (size // 64 + 1)
    payload = payload[:size]
    method = data.draw(st.sampled_from(['vng', 'edge_aware', 'bilinear']))
    img = call('decode_image', decode_image, payload, w, h, step, enc, data.draw(st.booleans()), method)
    if img is not None:
        assert img.gray.shape == (h, w) and img.gray.dtype == np.uint8


def t_image_to_gray(data):
    enc = data.draw(st.sampled_from(ENC))
    w, h = data.draw(st.integers(0, 20)), data.draw(st.integers(0, 20))
    ch, depth = ENCODINGS.get(enc, (1, 1))
    step = data.draw(st.one_of(st.just(w * ch * depth), st.integers(0, 200), st.just(U32)))
    size = data.draw(st.one_of(st.just(step * h if step < 4096 else 16), st.integers(0, 1024)))
    msg = Image(height=h, width=w, encoding=enc, is_bigendian=data.draw(st.integers(0, 1)), step=step)
    msg.data = bytes(size)
    call('image_to_gray', image_to_gray, msg)


def _k_strategy():
    fx = st.one_of(st.floats(1.0, 2000.0), floats_any)
    return st.one_of(
        st.builds(lambda f, cx, cy: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0], fx, floats_any, floats_any),
        st.lists(floats_any, min_size=0, max_size=12))


MODELS = ['plumb_bob', 'rational_polynomial', 'equidistant', '', 'fisheye', 'PLUMB_BOB', 'kannala']


def t_camera_info_dict(data):
    info = {'width': data.draw(st.one_of(st.integers(-5, 5000), st.sampled_from([2 ** 31, 0]))),
            'height': data.draw(st.one_of(st.integers(-5, 5000), st.sampled_from([2 ** 31, 0]))),
            'k': data.draw(_k_strategy()), 'd': data.draw(st.lists(floats_any, max_size=14)),
            'distortion_model': data.draw(st.sampled_from(MODELS))}
    for key in list(info):
        if data.draw(st.integers(0, 15)) == 0:
            del info[key]
    model = call('from_camera_info', CameraModel.from_camera_info, info)
    if model is not None:
        pts = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 2.0]])
        model.project(pts)
        model.undistort_points(np.array([[model.width / 2, model.height / 2]]))


def t_camera_info_msg(data):
    msg = CameraInfo(width=data.draw(u32), height=data.draw(u32),
                     distortion_model=data.draw(st.sampled_from(MODELS)))
    k = data.draw(_k_strategy())
    msg.k = (k + [0.0] * 9)[:9]
    msg.d = data.draw(st.lists(floats_any, max_size=14))
    info = camera_info_to_dict(msg)
    call('camera_info_msg', CameraModel.from_camera_info, info)


DEFAULT_DOC = None


def _default_doc():
    global DEFAULT_DOC
    if DEFAULT_DOC is None:
        import yaml
        DEFAULT_DOC = yaml.safe_load(Path(array_config.default_array_file()).read_text())
    return DEFAULT_DOC


junk = st.one_of(st.none(), st.booleans(), st.integers(-3, 10 ** 6), floats_any, st.text(max_size=8),
                 st.lists(floats_any, max_size=4),
                 st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def t_array_config(data):
    doc = copy.deepcopy(_default_doc())
    paths = list(_paths(doc))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        if not path:
            doc = data.draw(junk)
            break
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            if data.draw(st.integers(0, 4)) == 0 and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = data.draw(junk)
        except (KeyError, IndexError, TypeError):
            pass
    cfg = call('parse_array_config', parse_array_config, doc)
    if cfg is not None:
        cfg.by_channel()
        cfg.n_channels
        cfg.grid.n_cells


def t_odometry(data):
    msg = Odometry()
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (data.draw(floats_any) for _ in range(3))
    unit = data.draw(st.booleans())
    if unit:
        q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.3), math.cos(0.3)
    else:
        q.x, q.y, q.z, q.w = (data.draw(floats_any) for _ in range(4))
    msg.header.stamp = Time(sec=data.draw(st.integers(-2 ** 31, 2 ** 31 - 1)),
                            nanosec=data.draw(st.integers(0, U32)))
    out = call('odometry_to_transform', odometry_to_transform, msg)
    if out is not None:
        assert np.all(np.isfinite(out[1].rotation)) and np.all(np.isfinite(out[1].translation))


def t_markers(data):
    msg = MarkerArray()
    for _ in range(data.draw(st.integers(0, 4))):
        m = Marker(ns=data.draw(st.sampled_from(['microphones', 'sources', ''])),
                   id=data.draw(st.integers(-5, 20)),
                   action=data.draw(st.sampled_from([0, 1, 2, 3, 7])), text=data.draw(st.text(max_size=6)))
        m.pose.position.x = data.draw(floats_any)
        m.scale.x = data.draw(floats_any)
        msg.markers.append(m)
    call('marker_array_to_microphones', marker_array_to_microphones, msg)


def t_times(data):
    s = data.draw(floats_any)
    t = call('seconds_to_time', seconds_to_time, s)
    if t is not None:
        assert abs(time_to_seconds(t) - s) <= max(1e-9, abs(s) * 1e-15) + 1e-9
    call('ns_to_time', ns_to_time, data.draw(st.integers(-2 ** 70, 2 ** 70)))


# ---- seeded numpy mutation fuzzers of valid messages (the first version of this bench, commit 57c7bd8)
MUT_NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']


def _ints(rng, valid):
    choice = rng.integers(6)
    return [valid, 0, int(rng.integers(0, 2 * valid + 2)), valid + int(rng.integers(-8, 9)), U32,
            int(rng.integers(0, 1 << 20))][choice]


def fuzz_audio(rng):
    n = int(rng.integers(1, 600))
    x = rng.standard_normal((4, n)).astype(np.float32)
    if rng.random() < 0.2:
        x[rng.integers(4), rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf])
    msg = audio_to_pointcloud2(x, MUT_NAMES, int(rng.integers(0, 1 << 62)), 'base_link')
    for f in msg.fields:
        if rng.random() < 0.15:
            f.name = str(rng.choice(MUT_NAMES + ['', 'x', 'robot_left']))
        if rng.random() < 0.1:
            f.datatype = int(rng.integers(0, 10))
        if rng.random() < 0.1:
            f.offset = _ints(rng, f.offset)
        if rng.random() < 0.05:
            f.count = int(rng.integers(0, 4))
    if rng.random() < 0.2:
        msg.fields = list(msg.fields)[:int(rng.integers(0, 6))] + [
            PointField(name='extra', offset=16, datatype=7, count=1)] * int(rng.integers(0, 2))
    for attr, p in (('width', 0.15), ('height', 0.1), ('point_step', 0.15), ('row_step', 0.15)):
        if rng.random() < p:
            setattr(msg, attr, _ints(rng, getattr(msg, attr)))
    msg.is_bigendian = bool(rng.random() < 0.2)
    data = bytes(msg.data)
    r = rng.random()
    if r < 0.15:
        data = data[:int(rng.integers(0, len(data) + 1))]
    elif r < 0.25:
        data = data + rng.bytes(int(rng.integers(1, 64)))
    elif r < 0.3:
        data = rng.bytes(len(data))
    msg.data = data
    d = pointcloud2_to_audio(msg, expected_names=MUT_NAMES if rng.random() < 0.7 else None)
    assert d.frames.shape == (len(d.names), msg.width)


def fuzz_image(rng):
    enc = str(rng.choice(list(ENCODINGS)))
    w, h = int(rng.integers(1, 40)), int(rng.integers(1, 30))
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    data, step = encode_image(img, enc, padding=int(rng.integers(0, 4)))
    msg = Image(width=w, height=h, step=step, encoding=enc, data=data, is_bigendian=int(rng.random() < 0.2))
    for attr, p in (('width', 0.15), ('height', 0.15), ('step', 0.2)):
        if rng.random() < p:
            setattr(msg, attr, _ints(rng, getattr(msg, attr)) % (1 << 16))
    if rng.random() < 0.1:
        msg.encoding = str(rng.choice(['yuv422', '', 'MONO8', '8UC1', 'bayer_xyzw8', '16UC1', 'rgb16']))
    r = rng.random()
    if r < 0.15:
        msg.data = bytes(msg.data)[:int(rng.integers(0, len(msg.data) + 1))]
    elif r < 0.2:
        msg.data = bytes(msg.data) + rng.bytes(int(rng.integers(1, 100)))
    out = image_to_gray(msg)
    assert out.gray.shape == (msg.height, msg.width)


def fuzz_camera_info(rng):
    info = CameraInfo(width=int(rng.integers(0, 2000)), height=int(rng.integers(0, 2000)))
    k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    for i in range(9):
        if rng.random() < 0.1:
            k[i] = float(rng.choice([0.0, -1.0, np.nan, np.inf, rng.normal(0, 1000)]))
    info.k = k
    models = ['plumb_bob', 'rational_polynomial', 'equidistant', '', 'fisheye9']
    info.distortion_model = str(rng.choice(models))
    info.d = [float(v) for v in rng.normal(0, 0.1, int(rng.integers(0, 10)))]
    CameraModel.from_camera_info(camera_info_to_dict(info))


def fuzz_odometry(rng):
    msg = Odometry()
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q) * (1.0 if rng.random() < 0.6 else rng.uniform(0, 2))
    if rng.random() < 0.1:
        q[rng.integers(4)] = rng.choice([np.nan, np.inf])
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(v) for v in rng.normal(0, 10, 3))
    if rng.random() < 0.1:
        p.y = math.nan
    odometry_to_transform(msg)


def _mutation_target(name, fn):
    def target(data):
        rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 63 - 1)))
        call(name, fn, rng)
    target.__name__ = 't_' + name
    return target


TARGETS = [t_decode_packet_raw, t_decode_packet_mutated, t_pointcloud2_to_audio, t_cloud_fields,
           t_decode_image, t_image_to_gray, t_camera_info_dict, t_camera_info_msg, t_array_config, t_odometry,
           t_markers, t_times]
TARGETS += [_mutation_target('mutated_' + fn.__name__.replace('fuzz_', ''), fn)
            for fn in (fuzz_audio, fuzz_image, fuzz_camera_info, fuzz_odometry)]


def run_round(target, examples, seed):
    @settings(max_examples=examples, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck), report_multiple_bugs=False)
    @given(st.data())
    def wrapped(data):
        STATS.examples[target.__name__] += 1
        target(data)

    if seed is not None:
        wrapped = __import__('hypothesis').seed(seed)(wrapped)
    wrapped()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=3.0)
    ap.add_argument('--seconds', type=float, default=None, help='overrides --minutes')
    ap.add_argument('--examples', type=int, default=200, help='examples per target and round')
    ap.add_argument('--seed', type=int, default=None)
    args = ap.parse_args(argv)
    print(machine_line())
    budget = args.seconds if args.seconds is not None else 60.0 * args.minutes
    start = time.perf_counter()
    rnd = 0
    seen = set()
    while time.perf_counter() - start < budget:
        for target in TARGETS:
            if time.perf_counter() - start >= budget:
                break
            t0 = time.perf_counter()
            try:
                run_round(target, args.examples, None if args.seed is None else args.seed + rnd)
            except Exception as exc:  # noqa: BLE001 - an undocumented error class is exactly what we hunt
                key = (target.__name__, type(exc).__name__, str(exc)[:80])
                if key not in seen:
                    seen.add(key)
                    STATS.bugs.append((target.__name__, exc, traceback.format_exc()))
            STATS.seconds[target.__name__] += time.perf_counter() - t0
        rnd += 1
    elapsed = time.perf_counter() - start
    total = sum(STATS.examples.values())
    calls = sum(sum(c.values()) for c in STATS.outcomes.values())
    print(f'fuzz_conversions: {elapsed:.1f} s, {rnd} rounds, {total} examples ({total / elapsed:.0f}/s), '
          f'{calls} converter calls')
    print(f'{"target":<34}{"examples":>9}{"examples/s":>12}')
    for name in sorted(STATS.examples):
        sec = STATS.seconds[name] or elapsed
        print(f'{name:<34}{STATS.examples[name]:>9}{STATS.examples[name] / sec:>12.0f}')
    print(f'{"converter":<34}{"calls":>9}  outcomes')
    for name in sorted(STATS.outcomes):
        outcomes = ', '.join(f'{k} {v}' for k, v in STATS.outcomes[name].most_common())
        print(f'{name:<34}{sum(STATS.outcomes[name].values()):>9}  {outcomes}')
    known = {k: sum(v for o, v in c.items() if o.startswith('KNOWN BUG'))
             for k, c in STATS.outcomes.items()}
    for (conv_name, cls, text), why in KNOWN_BUGS.items():
        print(f'known bug (reported, not fixed here), hit {known.get(conv_name, 0)} times: {why}')
    print(f'undocumented exceptions: {len(STATS.bugs)}')
    for target, exc, tb in STATS.bugs:
        print(f'--- BUG in {target}: {type(exc).__name__}: {exc}\n{tb}')
    return 1 if STATS.bugs else 0


if __name__ == '__main__':
    sys.exit(main())
