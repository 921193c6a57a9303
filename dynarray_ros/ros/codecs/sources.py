# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node's best-source outputs: ``sources`` (MarkerArray), ``source`` (PointStamped), ``source_pose``.

``source_pose`` (geometry_msgs/PoseWithCovarianceStamped): the best source's position with its position
covariance (m^2, ``SourceCluster.covariance``) in the upper-left 3 x 3 block of the 6 x 6 covariance;
a source has no heading, so the orientation is the identity with variance ``ORIENTATION_VARIANCE``
(rad^2) on roll, pitch and yaw, and no correlation between position and orientation.
"""

import math
from typing import Sequence, Tuple

from geometry_msgs.msg import Point, PointStamped, PoseWithCovarianceStamped
import numpy as np
from visualization_msgs.msg import Marker, MarkerArray

from dynarray_ros.core.geometry import Transform
from dynarray_ros.ros.codecs.markers import color, sphere_marker
from dynarray_ros.ros.codecs.pose import pose_to_transform, pose_with_covariance_stamped
from dynarray_ros.ros.codecs.stamps import ConversionError, header, time_to_ns

#: colours (r, g, b, a) of the best cluster and of the others
BEST_RGBA = (1.0, 0.1, 0.1, 0.9)
OTHER_RGBA = (1.0, 0.6, 0.1, 0.6)
#: sphere diameter (m) of a one-cell cluster, and its growth per sqrt(cell): larger clusters look larger
BASE_DIAMETER = 0.1
DIAMETER_PER_SQRT_CELL = 0.02
#: height (m) of the L_c label text
LABEL_HEIGHT = 0.12
#: roll, pitch and yaw variance of ``source_pose``, rad^2: a sound source has no orientation; 1e6 rad^2 (a
#: 1000 rad sigma) is the large-variance convention for an unknown angle that consumers (e.g.
#: robot_localization) treat as "not measured"
ORIENTATION_VARIANCE = 1e6


def sources_marker_array(clusters: Sequence, frame_id: str, stamp, max_diameter: float = 1.0) -> MarkerArray:
    """
    Build the ``sources`` topic: DELETEALL, then per cluster a sphere and a text with its L_c.

    ``clusters`` are ``SourceCluster``-like (``centroid`` (3,) m, ``log_likelihood``, ``n_cells``), best
    first; the best is red, the others orange; sphere diameter grows with the cluster size (cells).
    """
    out = MarkerArray()
    out.markers.append(Marker(header=header(stamp, frame_id), ns='sources', action=Marker.DELETEALL))
    for i, c in enumerate(clusters):
        growth = DIAMETER_PER_SQRT_CELL * math.sqrt(max(int(c.n_cells), 0))
        diameter = min(max_diameter, BASE_DIAMETER + growth)
        rgba = BEST_RGBA if i == 0 else OTHER_RGBA
        out.markers.append(sphere_marker('sources', 2 * i, frame_id, stamp, c.centroid, diameter, rgba))
        label = Marker(header=header(stamp, frame_id), ns='sources', id=2 * i + 1,
                       type=Marker.TEXT_VIEW_FACING, action=Marker.ADD, text=f'L={c.log_likelihood:.1f}',
                       color=color((1.0, 1.0, 1.0, 1.0)))
        x, y, z = (float(v) for v in c.centroid)
        label.pose.position.x, label.pose.position.y, label.pose.position.z = x, y, z + diameter
        label.pose.orientation.w = 1.0
        label.scale.z = LABEL_HEIGHT
        out.markers.append(label)
    return out


def point_stamped(position, frame_id: str, stamp) -> PointStamped:
    """Build a ``geometry_msgs/PointStamped`` at ``position`` (3,) m (the ``source`` topic)."""
    x, y, z = (float(v) for v in position)
    return PointStamped(header=header(stamp, frame_id), point=Point(x=x, y=y, z=z))


def point_stamped_to_position(msg: PointStamped) -> Tuple[int, np.ndarray]:
    """
    Read a ``geometry_msgs/PointStamped``: ``(stamp_ns, position (3,) m in the header frame)``.

    Raises :class:`ConversionError` for a non-finite position.
    """
    p = msg.point
    position = np.array([p.x, p.y, p.z], dtype=float)
    if not np.all(np.isfinite(position)):
        raise ConversionError(f'point is not finite: {position.tolist()}')
    return time_to_ns(msg.header.stamp), position


def source_pose(position, covariance, frame_id: str, stamp) -> PoseWithCovarianceStamped:
    """Build ``source_pose``: ``position`` (3,) m with ``covariance`` (3, 3) m^2 (module docstring)."""
    msg = pose_with_covariance_stamped(Transform.from_pose(np.asarray(position, dtype=float), [0, 0, 0, 1]),
                                       frame_id, stamp)
    full = np.zeros((6, 6))
    full[:3, :3] = np.asarray(covariance, dtype=float).reshape(3, 3)
    full[3:, 3:] = np.eye(3) * ORIENTATION_VARIANCE
    msg.pose.covariance = full.ravel().tolist()
    return msg


def source_pose_to_position(msg: PoseWithCovarianceStamped) -> Tuple[int, np.ndarray, np.ndarray]:
    """
    Read ``source_pose``: ``(stamp_ns, position (3,) m, position covariance (3, 3) m^2)``.

    Raises :class:`ConversionError` for a non-finite position or covariance.
    """
    position = pose_to_transform(msg.pose.pose, 'source pose').translation
    cov = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)[:3, :3]
    if not np.all(np.isfinite(cov)):
        raise ConversionError('source pose covariance is not finite')
    return time_to_ns(msg.header.stamp), np.array(position, dtype=float), cov.copy()
