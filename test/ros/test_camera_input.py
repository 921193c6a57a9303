# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The camera input: CompressedImage codec (jpeg, png) and the image QoS by parameter (ros.image_input)."""

import cv2
import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.qos import ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CompressedImage  # noqa: E402

from dynarray_ros.ros.codecs.image import (  # noqa: E402
    compressed_to_gray, message_to_gray, pixels_to_compressed, pixels_to_image)
from dynarray_ros.ros.codecs.stamps import time_to_ns  # noqa: E402
from dynarray_ros.ros.image_input import (CAMERA_PARAMETERS, checked_image, IMAGE_DEPTH,  # noqa: E402
                                          image_qos)
from dynarray_ros.vision.camera_model import CameraModel  # noqa: E402
from dynarray_ros.vision.image_encoding import ImageEncodingError  # noqa: E402


def _smooth(h=48, w=64, seed=1):
    rng = np.random.default_rng(seed)
    low = rng.uniform(0, 255, (h // 8, w // 8, 3)).astype(np.float32)
    return np.clip(cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8)


@pytest.mark.parametrize('colour', [True, False])
def test_png_round_trips_exactly(colour):
    img = _smooth() if colour else cv2.cvtColor(_smooth(), cv2.COLOR_BGR2GRAY)
    msg = pixels_to_compressed(img, 'png', 'cam', 12.5)
    assert msg.format == ('bgr8; png compressed bgr8' if colour else 'mono8; png compressed mono8')
    assert msg.header.frame_id == 'cam' and time_to_ns(msg.header.stamp) == 12_500_000_000
    out = compressed_to_gray(msg)
    if colour:
        np.testing.assert_array_equal(out.color_bgr, img)
        np.testing.assert_array_equal(out.gray, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    else:
        assert out.color_bgr is None
        np.testing.assert_array_equal(out.gray, img)


def test_jpeg_decodes_close_to_the_pixels():
    img = _smooth()
    out = message_to_gray(pixels_to_compressed(img, 'jpeg', 'cam', 0))
    assert out.gray.shape == (48, 64) and out.color_bgr.shape == (48, 64, 3)
    err = out.gray.astype(float) - cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert np.sqrt(np.mean(err ** 2)) < 3.0


def test_message_to_gray_decodes_a_raw_image_too():
    img = _smooth()
    np.testing.assert_array_equal(message_to_gray(pixels_to_image(img, 'bgr8', 'cam', 0)).color_bgr, img)


@pytest.mark.parametrize('fmt, data, message', [
    ('bgr8; tiff compressed bgr8', b'II*\0', 'unsupported compressed format'),
    ('rgb8; compressedDepth png', b'', 'does not decode'),
    ('jpeg', b'\xff\xd8 not a jpeg', 'does not decode'),
])
def test_bad_compressed_images_are_refused(fmt, data, message):
    with pytest.raises(ImageEncodingError, match=message):
        compressed_to_gray(CompressedImage(format=fmt, data=data))


def test_image_qos_by_name():
    assert image_qos('sensor_data').reliability == ReliabilityPolicy.BEST_EFFORT
    assert image_qos('reliable').reliability == ReliabilityPolicy.RELIABLE
    assert image_qos('reliable').depth == IMAGE_DEPTH
    qos = {p.name: p for p in CAMERA_PARAMETERS}['image_qos']
    assert qos.default == 'sensor_data' and set(qos.choices) == {'sensor_data', 'reliable'}


def test_checked_image_decodes_for_its_camera_and_refuses_bad_or_mis_sized_images():
    camera = CameraModel(64, 48, [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]])
    gray = cv2.cvtColor(_smooth(), cv2.COLOR_BGR2GRAY)
    good = pixels_to_image(gray, 'mono8', 'cam', 1.5)
    decoded, refusal = checked_image(good, camera)
    assert refusal is None and decoded.gray.shape == (48, 64)
    small = pixels_to_image(gray[:24, :32].copy(), 'mono8', 'cam', 1.5)
    assert checked_image(small, camera) == (None, ('image size mismatch', 'image is 32x24 but camera_info '
                                                   'says 64x48; image skipped'))
    broken = pixels_to_image(gray, 'mono8', 'cam', 1.5)
    broken.data = bytes(10)                                   # truncated: the step says 64 bytes a row
    decoded, (key, message) = checked_image(broken, camera)
    assert decoded is None and key == 'bad images' and message.startswith('image refused: ')
