# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The camera input of mic_localizer: one image and one camera_info subscription, QoS and type by parameter.

``image_qos`` (read-only) is ``sensor_data`` (best effort, the default: best-effort and reliable cameras
both connect, a lost image is not resent) or ``reliable`` (only reliable cameras connect, without loss);
either keeps a history of `IMAGE_DEPTH` so a burst of a faster-than-real-time replay is not dropped.
``compressed`` (read-only) subscribes sensor_msgs/CompressedImage on ``image_raw/compressed`` (jpeg, png)
instead of sensor_msgs/Image on ``image_raw``. ``rectified`` (read-only) says the images are already
rectified (an ``image_rect`` topic remapped onto the input): the camera model is then camera_info's P
without distortion (`vision.image_intake.camera_info_intrinsics`).

Images are taken serialised: one with more bytes than the node's ``max_image_bytes`` (plus the header's
share) is refused before it is deserialised, warned and counted (``oversize images``); the others are
deserialised and handed on. `checked_image` decodes one for a camera, or says why it is refused.
"""

from typing import Callable, Optional, Tuple

from rclpy.qos import HistoryPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from dynarray_ros.ros.codecs.image import message_to_gray
from dynarray_ros.ros.node_base import ParameterSpec

#: images and camera_infos the subscriptions keep: a replay's burst fits, a live camera is read at once
IMAGE_DEPTH = 20
#: serialised bytes of an image message besides its pixel data (header, encoding, sizes)
IMAGE_OVERHEAD_BYTES = 4096
#: image_qos -> reliability of the image and camera_info subscriptions
IMAGE_QOS = {'sensor_data': qos_profile_sensor_data.reliability, 'reliable': ReliabilityPolicy.RELIABLE}

#: the parameters of the camera input (mic_localizer's table)
CAMERA_PARAMETERS = (
    ParameterSpec('image_qos', 'sensor_data', 'QoS of the `image_raw` and `camera_info` subscriptions: '
                  'sensor_data (best effort: best-effort and reliable cameras connect) or reliable '
                  '(reliable cameras only, no image lost).', read_only=True, choices=tuple(IMAGE_QOS)),
    ParameterSpec('rectified', False, 'The images are rectified (`image_rect` remapped onto `image_raw`): '
                  'the camera model is camera_info\'s P with no distortion; a camera_info with non-zero D '
                  'is warned (`rectified but distorted camera_info`).', read_only=True),
    ParameterSpec('compressed', False, 'Subscribe sensor_msgs/CompressedImage (jpeg, png) on '
                  '`image_raw/compressed` instead of sensor_msgs/Image on `image_raw`.', read_only=True),
)


def image_qos(name: str, depth: int = IMAGE_DEPTH) -> QoSProfile:
    """Return the QoS profile an ``image_qos`` value names (volatile, keep last ``depth``)."""
    return QoSProfile(reliability=IMAGE_QOS[name], durability=qos_profile_sensor_data.durability,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


class SerializedImages:
    """The image callback: refuse an oversize message unread, deserialise the others (module docstring)."""

    def __init__(self, node, message_class, on_image: Callable, warn: Callable[[str, str], None]):
        self.node, self.message_class, self.on_image, self.warn = node, message_class, on_image, warn

    def __call__(self, data: bytes):
        """Take one serialised image message."""
        limit = int(self.node.get_parameter('max_image_bytes').value)
        if len(data) > limit + IMAGE_OVERHEAD_BYTES:
            self.warn('oversize images', f'image message of {len(data)} bytes refused unread: more than '
                      f'max_image_bytes ({limit})')
            self.node.note_burst(len(data))
            return
        self.on_image(deserialize_message(data, self.message_class))


def subscribe_camera(node, on_image: Callable, on_camera_info: Callable,
                     warn: Callable[[str, str], None]) -> QoSProfile:
    """
    Subscribe the image input and ``camera_info`` of ``node`` as its parameters say (module docstring).

    ``on_image`` gets each sensor_msgs/Image or CompressedImage that is not oversize (``warn`` says why
    one is), ``on_camera_info`` each CameraInfo, on the executor thread; returns the QoS used.
    """
    qos = image_qos(node.get_parameter('image_qos').value)
    compressed = node.get_parameter('compressed').value
    message_class = CompressedImage if compressed else Image
    node.create_subscription(message_class, 'image_raw/compressed' if compressed else 'image_raw',
                             SerializedImages(node, message_class, on_image, warn), qos, raw=True)
    node.create_subscription(CameraInfo, 'camera_info', on_camera_info, qos)
    return qos


def checked_image(msg, camera) -> Tuple[Optional[object], Optional[Tuple[str, str]]]:
    """
    Decode an image message for ``camera`` (a ``vision.camera_model.CameraModel``).

    Returns ``(decoded, None)`` (``ros.codecs.image.message_to_gray``'s result; a Bayer image keeps its raw
    mosaic for the corner refinement), or ``(None, (warning key, message))`` for an image that cannot be
    decoded or whose size is not the camera's.
    """
    try:
        decoded = message_to_gray(msg)
    except ValueError as exc:  # ImageEncodingError is a ValueError
        return None, ('bad images', f'image refused: {exc}')
    height, width = decoded.gray.shape[:2]
    if (width, height) != (camera.width, camera.height):
        return None, ('image size mismatch', f'image is {width}x{height} but camera_info says '
                      f'{camera.width}x{camera.height}; image skipped')
    return decoded, None
