# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The camera ``image_raw`` (sensor_msgs/Image): decoded to grey and colour by ``vision.image_encoding``."""

from dynarray_ros.vision.image_encoding import decode_image, DecodedImage


def image_to_gray(msg, demosaic_method: str = 'edge_aware') -> DecodedImage:
    """
    Decode a ``sensor_msgs/Image`` with :func:`~dynarray_ros.vision.image_encoding.decode_image`.

    Returns ``DecodedImage`` (``gray`` (h, w) uint8, ``color_bgr`` (h, w, 3) uint8 or None); raises
    ``ImageEncodingError`` for unknown encodings, bad sizes or truncated data.
    """
    return decode_image(msg.data, msg.width, msg.height, msg.step, msg.encoding,
                        is_bigendian=bool(msg.is_bigendian), demosaic_method=demosaic_method)
