# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The camera ``image_raw`` (sensor_msgs/Image): built from pixels, decoded by ``vision.image_encoding``."""

import numpy as np
from sensor_msgs.msg import Image

from dynarray_ros.ros.codecs.stamps import header
from dynarray_ros.vision.image_encoding import decode_image, DecodedImage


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
