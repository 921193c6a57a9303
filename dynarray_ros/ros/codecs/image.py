# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The camera ``image_raw`` (sensor_msgs/Image) and ``image_raw/compressed`` (sensor_msgs/CompressedImage).

An Image is built from pixels and decoded by ``vision.image_encoding``; a CompressedImage (format jpeg or
png, as image_transport's compressed plugin writes it, e.g. ``bgr8; jpeg compressed bgr8``) is built with
``cv2.imencode`` and decoded with ``cv2.imdecode``.
"""

import cv2
import numpy as np
from sensor_msgs.msg import CompressedImage, Image

from dynarray_ros.ros.codecs.stamps import header
from dynarray_ros.vision.image_encoding import decode_image, DecodedImage, ImageEncodingError

#: the compressed formats decoded (the words looked for in CompressedImage.format) -> file extension
COMPRESSED_FORMATS = {'jpeg': '.jpg', 'jpg': '.jpg', 'png': '.png'}


def pixels_to_image(pixels, encoding: str, frame_id: str, stamp) -> Image:
    """
    Build a ``sensor_msgs/Image`` of pixels already in the layout of ``encoding``, rows unpadded.

    Parameters
    ----------
    pixels : ndarray, shape (h, w) or (h, w, 3), uint8
        (h, w) for one-byte encodings (mono8, the raw mosaic of bayer_*8); (h, w, 3) BGR for bgr8, and
        for rgb8, whose channels are written in RGB order.
    encoding : str
        The message's encoding.
    frame_id : str
        The camera's optical frame.
    stamp : Time, int ns or float s
        Exposure time.

    """
    img = np.ascontiguousarray(pixels, dtype=np.uint8)
    if encoding == 'rgb8':
        img = np.ascontiguousarray(img[:, :, ::-1])
    return Image(header=header(stamp, frame_id), height=int(img.shape[0]), width=int(img.shape[1]),
                 encoding=encoding, is_bigendian=0, step=int(img.strides[0]), data=img.tobytes())


def image_to_gray(msg, demosaic_method: str = 'edge_aware') -> DecodedImage:
    """
    Decode a ``sensor_msgs/Image`` with :func:`~dynarray_ros.vision.image_encoding.decode_image`.

    Returns ``DecodedImage`` (``gray`` (h, w) uint8, ``color_bgr`` (h, w, 3) uint8 or None); raises
    ``ImageEncodingError`` for unknown encodings, bad sizes or truncated data.
    """
    return decode_image(msg.data, msg.width, msg.height, msg.step, msg.encoding,
                        is_bigendian=bool(msg.is_bigendian), demosaic_method=demosaic_method)


def pixels_to_compressed(pixels, fmt: str, frame_id: str, stamp) -> CompressedImage:
    """
    Build a ``sensor_msgs/CompressedImage`` of ``pixels`` ((h, w) grey or (h, w, 3) BGR uint8).

    ``fmt`` is ``'jpeg'`` or ``'png'``; the message's format is image_transport's
    ``'<mono8|bgr8>; <fmt> compressed <mono8|bgr8>'``. ``stamp``: Time, int ns or float s.
    """
    img = np.ascontiguousarray(pixels, dtype=np.uint8)
    ok, data = cv2.imencode(COMPRESSED_FORMATS[fmt], img)
    if not ok:
        raise ImageEncodingError(f'cv2.imencode cannot write {fmt}')
    enc = 'mono8' if img.ndim == 2 else 'bgr8'
    return CompressedImage(header=header(stamp, frame_id), format=f'{enc}; {fmt} compressed {enc}',
                           data=data.tobytes())


def compressed_to_gray(msg) -> DecodedImage:
    """
    Decode a ``sensor_msgs/CompressedImage`` (jpeg or png) with ``cv2.imdecode``.

    Returns ``DecodedImage`` (``gray`` (h, w) uint8, ``color_bgr`` (h, w, 3) uint8 or None for a grey
    image); raises ``ImageEncodingError`` for another format or data that does not decode.
    """
    words = str(msg.format).lower().replace(';', ' ').split()
    if not any(w in COMPRESSED_FORMATS for w in words):
        raise ImageEncodingError(f'unsupported compressed format {msg.format!r} (supported: jpeg, png)')
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    except cv2.error:  # OpenCV raises for some malformed streams instead of returning None
        img = None
    if img is None or img.size == 0:
        raise ImageEncodingError(f'compressed image ({msg.format!r}, {len(msg.data)} bytes) does not decode')
    if img.dtype != np.uint8:
        raise ImageEncodingError(f'compressed image has {img.dtype} pixels; 8-bit images are supported')
    if img.ndim == 2:
        return DecodedImage(gray=img, color_bgr=None)
    color = img if img.shape[2] == 3 else cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return DecodedImage(gray=cv2.cvtColor(color, cv2.COLOR_BGR2GRAY), color_bgr=color)


def message_to_gray(msg) -> DecodedImage:
    """Decode an Image (:func:`image_to_gray`) or a CompressedImage (:func:`compressed_to_gray`)."""
    if isinstance(msg, CompressedImage):
        return compressed_to_gray(msg)
    return image_to_gray(msg)
