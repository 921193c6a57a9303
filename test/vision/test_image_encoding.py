# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Image byte layouts of the topic contract: round trips, byte order, padding, errors, Bayer demosaicing."""

import cv2
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from dynarray_ros.vision.image_encoding import (BAYER_PATTERNS, decode_image, demosaic, DEMOSAIC_METHODS,
                                                encode_image, ENCODINGS, ImageEncodingError, mosaic_bgr,
                                                vng_is_reliable)

H, W = 48, 64
#: the 4:2:2 encodings with the byte of Y in each 2-byte pixel (ROS yuv422 is UYVY, yuv422_yuy2 YUYV)
YUV422 = {'yuv422': 1, 'uyvy': 1, 'yuv422_yuy2': 0, 'yuyv': 0}


def _colour_image(seed=0, h=H, w=W):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def _smooth_colour_image(seed=0, h=240, w=320):
    rng = np.random.default_rng(seed)
    low = rng.uniform(0, 255, (h // 20, w // 20, 3)).astype(np.float32)
    return np.clip(cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8)


def _psnr(a, b, border=4):
    err = a[border:-border, border:-border].astype(float) - b[border:-border, border:-border]
    return 10 * np.log10(255.0 ** 2 / np.mean(err ** 2))


def _squares_image():
    """Dark squares at several angles on a light ground, anti-aliased (a fiducial's edges)."""
    img = np.full((240, 320, 3), 230, np.uint8)
    for angle, centre in [(0, (160, 120)), (17, (80, 60)), (33, (240, 180)), (58, (70, 180))]:
        box = cv2.boxPoints((centre, (50, 50), angle))
        cv2.fillPoly(img, [np.round(box * 16).astype(np.int32)], (20, 20, 20), cv2.LINE_AA, shift=4)
    return img


@pytest.mark.parametrize('padding', [0, 5])
@pytest.mark.parametrize('encoding', ['bgr8', 'rgb8', 'bgra8', 'rgba8'])
def test_colour_encodings_round_trip_exactly(encoding, padding):
    img = _colour_image()
    data, step = encode_image(img, encoding, padding=padding)
    assert step == W * ENCODINGS[encoding][0] + padding and len(data) == step * H
    out = decode_image(data, W, H, step, encoding)
    np.testing.assert_array_equal(out.color_bgr, img)
    np.testing.assert_array_equal(out.gray, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))


def test_channel_order_in_the_bytes():
    # one pure-red pixel: R first in rgb8/rgba8, last colour byte in bgr8/bgra8
    red = np.zeros((1, 1, 3), np.uint8)
    red[0, 0, 2] = 200
    assert encode_image(red, 'rgb8')[0] == bytes([200, 0, 0])
    assert encode_image(red, 'bgr8')[0] == bytes([0, 0, 200])
    assert encode_image(red, 'rgba8')[0] == bytes([200, 0, 0, 255])
    assert decode_image(bytes([200, 0, 0, 7]), 1, 1, 4, 'rgba8').color_bgr[0, 0].tolist() == [0, 0, 200]
    assert decode_image(bytes([0, 0, 200, 7]), 1, 1, 4, 'bgra8').color_bgr[0, 0].tolist() == [0, 0, 200]


@pytest.mark.parametrize('padding', [0, 3])
def test_mono8_round_trip(padding):
    img = _colour_image()[..., 0]
    data, step = encode_image(img, 'mono8', padding=padding)
    out = decode_image(data, W, H, step, 'mono8')
    np.testing.assert_array_equal(out.gray, img)
    assert out.color_bgr is None


@pytest.mark.parametrize('bigendian', [False, True])
@pytest.mark.parametrize('padding', [0, 2])
def test_mono16_byte_order_and_scaling(bigendian, padding):
    # a 12-bit sensor delivered as mono16
    rng = np.random.default_rng(4)
    img16 = rng.integers(0, 4096, (H, W)).astype(np.uint16)
    img16[0, 0] = 4095
    data, step = encode_image(img16, 'mono16', is_bigendian=bigendian, padding=padding)
    assert step == 2 * W + padding
    first = data[:2]
    assert first == (bytes([0x0F, 0xFF]) if bigendian else bytes([0xFF, 0x0F]))
    auto = decode_image(data, W, H, step, 'mono16', is_bigendian=bigendian)
    np.testing.assert_array_equal(auto.gray, np.rint(img16 * (255.0 / 4095.0)).astype(np.uint8))
    full = decode_image(data, W, H, step, 'mono16', is_bigendian=bigendian, mono16_bits=16)
    np.testing.assert_array_equal(full.gray, np.rint(img16 * (255.0 / 65535.0)).astype(np.uint8))
    # the wrong byte order gives a different image (the flag is honoured)
    wrong = decode_image(data, W, H, step, 'mono16', is_bigendian=not bigendian)
    assert np.mean(np.abs(wrong.gray.astype(int) - auto.gray)) > 20


def test_mono16_from_8bit_uses_the_full_range():
    img = _colour_image()[..., 1]
    data, step = encode_image(img, 'mono16')
    np.testing.assert_array_equal(decode_image(data, W, H, step, 'mono16').gray, img)


@pytest.mark.parametrize('pattern', BAYER_PATTERNS)
def test_bayer_mosaic_layout(pattern):
    img = np.zeros((4, 4, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 10, 20, 30  # B, G, R
    data, step = encode_image(img, 'bayer_%s8' % pattern)
    top_left_block = [data[0], data[1], data[step], data[step + 1]]
    assert top_left_block == [{'r': 30, 'g': 20, 'b': 10}[c] for c in pattern]


@pytest.mark.parametrize('method', DEMOSAIC_METHODS)
@pytest.mark.parametrize('pattern', BAYER_PATTERNS)
def test_bayer_demosaic_recovers_a_colour_image(pattern, method):
    img = _smooth_colour_image()
    data, step = encode_image(img, 'bayer_%s8' % pattern, padding=6)
    out = decode_image(data, 320, 240, step, 'bayer_%s8' % pattern, demosaic_method=method)
    assert _psnr(out.color_bgr, img) > 40.0
    # read with any other pattern the colours are wrong: the ROS -> OpenCV naming is not off by one
    for other in BAYER_PATTERNS:
        if other != pattern:
            assert _psnr(demosaic(mosaic_bgr(img, pattern), other, method), img) < 30.0


@pytest.mark.parametrize('pattern', BAYER_PATTERNS)
def test_edge_aware_demosaic_blurs_fiducial_edges_less(pattern):
    img = _squares_image()
    edges = cv2.dilate(cv2.Canny(img, 50, 150), np.ones((5, 5), np.uint8)) > 0
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
    data, step = encode_image(img, 'bayer_%s8' % pattern)
    rms = {}
    for method in DEMOSAIC_METHODS:
        out = decode_image(data, 320, 240, step, 'bayer_%s8' % pattern, demosaic_method=method)
        rms[method] = np.sqrt(np.mean((out.gray.astype(float) - gray)[edges] ** 2))
    # measured: bilinear ~17, edge-aware ~12, VNG ~5 gray levels RMS at the edges
    assert rms['edge_aware'] < 0.85 * rms['bilinear']
    if vng_is_reliable():
        assert rms['vng'] < 0.5 * rms['bilinear']
    else:  # an OpenCV with the shifted VNG output: 'vng' must have fallen back to the edge-aware method
        assert rms['vng'] == rms['edge_aware']


@pytest.mark.parametrize('method', ('edge_aware', 'bilinear'))
def test_camera_gamma_demosaics_in_linear_light(method):
    """
    Thin black bars on white seen through a gamma-2.2 Bayer camera with unequal filter gains: demosaicing
    the encoded values darkens the edges (the dark print grows, small tags come out large); linearizing
    the mosaic first gives the luminance of the linear light."""
    from scipy.special import ndtr
    gamma = 2.2
    to_linear = (np.arange(256) / 255.0) ** gamma
    rng = np.random.default_rng(0)
    errors = {1.0: [], gamma: []}
    for _ in range(6):
        yy, xx = np.mgrid[0:96, 0:96].astype(float)
        angle = rng.uniform(0, np.pi)
        d = (xx - 48) * np.cos(angle) + (yy - 48) * np.sin(angle) + rng.uniform(-1, 1)
        light = 0.9 - 0.86 * ndtr(d / 0.7) * (1 - ndtr((d - 3.0) / 0.7))   # a 3 px bar, blurred
        bgr = light[..., None] * np.array([0.7, 1.0, 0.55])
        ideal = cv2.cvtColor(bgr.astype(np.float32), cv2.COLOR_BGR2GRAY)
        data, step = encode_image(np.rint(bgr ** (1 / gamma) * 255).astype(np.uint8), 'bayer_rggb8')
        near_edges = ((np.abs(d) < 2) | (np.abs(d - 3) < 2))[8:-8, 8:-8]
        for camera_gamma in errors:
            out = decode_image(data, 96, 96, step, 'bayer_rggb8', demosaic_method=method,
                               camera_gamma=camera_gamma)
            assert out.bayer_pattern == 'rggb' and out.mosaic.shape == (96, 96)
            err = to_linear[out.gray] - ideal
            errors[camera_gamma].append(err[8:-8, 8:-8][near_edges])
    bias = {g: float(np.mean(np.concatenate(e))) for g, e in errors.items()}
    # measured (edge-aware): -0.017 encoded, +0.001 linearized (linear light, white = 0.9)
    assert bias[1.0] < -0.01 and abs(bias[gamma]) < 0.004, bias
    with pytest.raises(ImageEncodingError, match='camera_gamma'):
        decode_image(data, 96, 96, step, 'bayer_rggb8', camera_gamma=0.0)
    mono, mono_step = encode_image(np.zeros((4, 4), np.uint8), 'mono8')
    assert decode_image(mono, 4, 4, mono_step, 'mono8').mosaic is None


@pytest.mark.parametrize('encoding', sorted(ENCODINGS))
def test_every_encoding_round_trips_through_bytes(encoding):
    img = _smooth_colour_image(seed=7, h=60, w=80)
    data, step = encode_image(img, encoding, padding=4)
    out = decode_image(bytearray(data), 80, 60, step, encoding)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert out.gray.shape == (60, 80) and out.gray.dtype == np.uint8
    if encoding.startswith('mono'):
        np.testing.assert_array_equal(out.gray, gray)
    elif encoding.startswith('bayer'):
        assert _psnr(out.color_bgr, img) > 35.0
    elif encoding in YUV422:
        assert _psnr(out.color_bgr, img) > 35.0
    else:
        np.testing.assert_array_equal(out.color_bgr, img)


@pytest.mark.parametrize('args, message', [
    (dict(encoding='yuv420'), "unknown image encoding 'yuv420'"),
    (dict(encoding='16UC1'), "unknown image encoding '16UC1'"),
    (dict(width=0), 'image size must be positive'),
    (dict(height=0, data=b''), 'image size must be positive'),
    (dict(step=3 * W - 1), r'step 191 is smaller than width \* bytes_per_pixel = 64 \* 3 = 192'),
    (dict(data=bytes(3 * W * H - 1)), r'truncated image data: 9215 bytes, expected step \* height'),
])
def test_bad_layouts_raise_with_the_reason(args, message):
    call = dict(data=bytes(3 * W * H), width=W, height=H, step=3 * W, encoding='bgr8')
    call.update(args)
    with pytest.raises(ImageEncodingError, match=message):
        decode_image(**call)


def test_mono16_step_counts_two_bytes_per_pixel():
    with pytest.raises(ImageEncodingError, match='smaller than width'):
        decode_image(bytes(W * H), W, H, W, 'mono16')


def test_unknown_demosaic_method_is_refused():
    data, step = encode_image(_colour_image(), 'bayer_rggb8')
    with pytest.raises(ImageEncodingError, match="unknown demosaic method 'nearest'"):
        decode_image(data, W, H, step, 'bayer_rggb8', demosaic_method='nearest')


def test_accepts_ros_style_buffers():
    import array
    img = _colour_image()
    data, step = encode_image(img, 'rgb8')
    for buf in (array.array('B', data), memoryview(data), np.frombuffer(data, np.uint8), list(data)):
        np.testing.assert_array_equal(decode_image(buf, W, H, step, 'rgb8').color_bgr, img)


def test_decoded_arrays_are_writable_copies():
    img = _colour_image()
    data = bytearray(encode_image(img, 'bgr8')[0])
    out = decode_image(data, W, H, 3 * W, 'bgr8')
    out.color_bgr[0, 0] = 1  # callers draw on it
    data[0] = 99  # and the message buffer may be reused
    assert out.color_bgr[1, 1].tolist() == img[1, 1].tolist() and out.color_bgr[0, 0, 0] == 1


@settings(max_examples=150, deadline=None)
@given(data=st.binary(max_size=600), width=st.integers(-2, 12), height=st.integers(-2, 12),
       step=st.integers(-4, 60), encoding=st.sampled_from(sorted(ENCODINGS) + ['yuv420', '', 'BGR8']),
       bigendian=st.booleans())
def test_arbitrary_messages_decode_or_raise_image_encoding_error(data, width, height, step, encoding,
                                                                 bigendian):
    try:
        out = decode_image(data, width, height, step, encoding, is_bigendian=bigendian)
    except ImageEncodingError:
        return
    assert out.gray.shape == (height, width) and out.gray.dtype == np.uint8
    assert out.color_bgr is None or out.color_bgr.shape == (height, width, 3)


@pytest.mark.parametrize('padding', [0, 3])
@pytest.mark.parametrize('encoding', sorted(YUV422))
def test_yuv422_round_trip_and_grey_is_the_luma(encoding, padding):
    img = _smooth_colour_image(seed=3, h=60, w=80)
    data, step = encode_image(img, encoding, padding=padding)
    assert step == 2 * 80 + padding and len(data) == step * 60
    out = decode_image(data, 80, 60, step, encoding)
    rows = np.frombuffer(data, np.uint8).reshape(60, step)[:, :160].reshape(60, 80, 2)
    np.testing.assert_array_equal(out.gray, rows[:, :, YUV422[encoding]])
    assert out.mosaic is None and _psnr(out.color_bgr, img) > 35.0
    # limited-range luma: within 2 levels of 16 + 219/255 of the BT.601 grey
    expected = 16 + cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float) * 219 / 255
    assert np.abs(out.gray - expected).max() <= 2.0


def test_yuv422_byte_orders_differ_as_named():
    grey = np.tile(np.arange(0, 256, 64, dtype=np.uint8), (2, 1))  # 2 x 4, neutral: U = V = 128
    uyvy, _ = encode_image(grey, 'uyvy')
    yuyv, _ = encode_image(grey, 'yuyv')
    assert uyvy[0::2] == bytes([128]) * 8 and yuyv[1::2] == bytes([128]) * 8
    assert uyvy[1::2] == yuyv[0::2]
    assert encode_image(grey, 'yuv422') == encode_image(grey, 'uyvy')


@pytest.mark.parametrize('encoding', sorted(YUV422))
def test_yuv422_needs_an_even_width(encoding):
    with pytest.raises(ImageEncodingError, match='even width'):
        decode_image(bytes(2 * 5 * 4), 5, 4, 10, encoding)
    with pytest.raises(ImageEncodingError, match='even width'):
        encode_image(np.zeros((4, 5, 3), np.uint8), encoding)
