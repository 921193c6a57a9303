# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Mutation fuzzing of the message -> array conversions for a fixed time (issue 6: "no exception escapes").

Valid audio packets (PointCloud2), images (every contract encoding), camera_info and odometry messages are
mutated at random (sizes, steps, field names/types/offsets, encodings, truncated or extended data, random
bytes, NaN/Inf values) and fed to the readers of ``dynarray_ros.nodes.conversions``. Only the project's
error classes (``AudioPacketError``, ``ImageEncodingError``, ``CameraModelError``, ``ConversionError``)
may come out; anything else is printed with the input that caused it and makes the exit status 1.

Usage: python bench/fuzz_conversions.py [--seconds 180] [--seed 0]
"""

import argparse
import math
import time
import traceback

import numpy as np
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, PointField

from dynarray_ros.audio_packet import AudioPacketError
from dynarray_ros.camera_model import CameraModel, CameraModelError
from dynarray_ros.image_encoding import encode_image, ENCODINGS, ImageEncodingError
from dynarray_ros.nodes import conversions as cv

NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']
OURS = (AudioPacketError, ImageEncodingError, CameraModelError, cv.ConversionError)
U32 = 2 ** 32 - 1


def _ints(rng, valid):
    choice = rng.integers(6)
    return [valid, 0, int(rng.integers(0, 2 * valid + 2)), valid + int(rng.integers(-8, 9)), U32,
            int(rng.integers(0, 1 << 20))][choice]


def fuzz_audio(rng):
    n = int(rng.integers(1, 600))
    x = rng.standard_normal((4, n)).astype(np.float32)
    if rng.random() < 0.2:
        x[rng.integers(4), rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf])
    msg = cv.audio_to_pointcloud2(x, NAMES, int(rng.integers(0, 1 << 62)), 'base_link')
    for f in msg.fields:
        if rng.random() < 0.15:
            f.name = str(rng.choice(NAMES + ['', 'x', 'robot_left']))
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
    d = cv.pointcloud2_to_audio(msg, expected_names=NAMES if rng.random() < 0.7 else None)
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
    out = cv.image_to_gray(msg)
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
    CameraModel.from_camera_info(cv.camera_info_to_dict(info))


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
    cv.odometry_to_transform(msg)


TARGETS = {'audio': fuzz_audio, 'image': fuzz_image, 'camera_info': fuzz_camera_info,
           'odometry': fuzz_odometry}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=180.0, help='total fuzzing time (s)')
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    stats = {name: {'inputs': 0, 'accepted': 0, 'refused': 0, 'escaped': 0} for name in TARGETS}
    deadline = time.monotonic() + args.seconds
    escaped = 0
    while time.monotonic() < deadline:
        for name, fn in TARGETS.items():
            s = stats[name]
            s['inputs'] += 1
            state = rng.bit_generator.state
            try:
                fn(rng)
                s['accepted'] += 1
            except OURS:
                s['refused'] += 1
            except Exception:  # noqa: B902 - this is what the fuzzer looks for
                s['escaped'] += 1
                escaped += 1
                if escaped <= 5:
                    print(f'ESCAPED from {name} (rng state {state}):\n{traceback.format_exc()}')
    print(f'fuzzed {args.seconds:.0f} s, seed {args.seed}')
    print(f'{"target":<12} {"inputs":>9} {"accepted":>9} {"refused":>9} {"escaped":>8}')
    for name, s in stats.items():
        print(f'{name:<12} {s["inputs"]:>9} {s["accepted"]:>9} {s["refused"]:>9} {s["escaped"]:>8}')
    return 1 if escaped else 0


if __name__ == '__main__':
    raise SystemExit(main())
