# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The robot pose input of a node: the ``odom`` subscription with the message type its ``pose_type`` names.

``pose_type`` (read-only) is ``odometry`` (nav_msgs/Odometry, the default), ``pose_with_covariance``
(geometry_msgs/PoseWithCovarianceStamped, e.g. nav2's ``amcl_pose``) or ``pose``
(geometry_msgs/PoseStamped); the topic stays ``odom`` and is remapped by the user (``-r odom:=amcl_pose``).
Each message is decoded by its ``ros.codecs`` reader (nav_msgs/Odometry from the serialized bytes of a raw
subscription, `SERIALIZED_READERS`: the most frequent input of a node, at half the CPU per message); a
message that cannot be decoded is warned (``bad odometry``) and dropped, a good one handed on as
``(stamp_ns, frame_id, Transform)``. What the frame means is ``core.odometry_intake``'s rule.
"""

from typing import Callable

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry

from dynarray_ros.core.geometry import PoseBuffer
from dynarray_ros.ros.codecs.odometry import odometry_to_pose, serialized_odometry_to_pose
from dynarray_ros.ros.codecs.pose import pose_stamped_to_transform, pose_with_covariance_to_transform
from dynarray_ros.ros.node_base import ParameterSpec

#: pose_type -> (message class, reader returning (stamp_ns, frame_id, Transform))
POSE_TYPES = {
    'odometry': (Odometry, odometry_to_pose),
    'pose_with_covariance': (PoseWithCovarianceStamped, pose_with_covariance_to_transform),
    'pose': (PoseStamped, pose_stamped_to_transform),
}
#: pose_type -> reader of the serialized message, for the types a node subscribes to raw
SERIALIZED_READERS = {'odometry': serialized_odometry_to_pose}

#: the parameter of every node that takes the robot pose
POSE_TYPE = ParameterSpec('pose_type', 'odometry', 'Message type of the robot pose on `odom`: odometry '
                          '(nav_msgs/Odometry), pose_with_covariance '
                          '(geometry_msgs/PoseWithCovarianceStamped, e.g. remapped to amcl_pose) or pose '
                          '(geometry_msgs/PoseStamped); its frame is the world frame.', read_only=True,
                          choices=tuple(POSE_TYPES))


def pose_buffer(node) -> PoseBuffer:
    """Return the pose buffer of ``node``'s ``odom_tolerance``, ``time_jump`` and ``time_confirm``."""
    return PoseBuffer(tolerance_s=float(node.get_parameter('odom_tolerance').value),
                      max_time_jump_s=float(node.get_parameter('time_jump').value),
                      time_confirm=int(node.get_parameter('time_confirm').value))


class PoseSubscription:
    """
    Subscribes ``odom`` on ``node`` with the type of its ``pose_type`` parameter (module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
        The node (declares `POSE_TYPE` in its table).
    on_pose : callable(stamp_ns, frame_id, transform)
        Called with every decoded pose, on the executor thread.
    warn : callable(key, message)
        The node's counted, throttled warning.
    depth : int
        Subscription history depth.

    """

    def __init__(self, node, on_pose: Callable, warn: Callable[[str, str], None], depth: int):
        self.pose_type = node.get_parameter(POSE_TYPE.name).value
        message_class, self.read = POSE_TYPES[self.pose_type]
        raw = self.pose_type in SERIALIZED_READERS
        self.read = SERIALIZED_READERS.get(self.pose_type, self.read)
        self.warn = warn
        self.on_pose = on_pose
        node.create_subscription(message_class, 'odom', self, depth, raw=raw)

    def __call__(self, msg):
        """Decode ``msg`` (a message, or its bytes when raw) and hand the pose on, or warn why not."""
        try:
            stamp_ns, frame_id, transform = self.read(msg)
        except (ValueError, TypeError) as exc:  # ConversionError is a ValueError
            self.warn('bad odometry', f'odometry refused: {exc}')
            return
        self.on_pose(stamp_ns, frame_id, transform)
