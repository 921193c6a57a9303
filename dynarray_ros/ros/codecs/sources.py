# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The fusion node's outputs ``sources`` (visualization_msgs/MarkerArray) and ``source`` (PointStamped)."""

import math
from typing import Sequence, Tuple

from geometry_msgs.msg import Point, PointStamped
import numpy as np
from visualization_msgs.msg import Marker, MarkerArray

from dynarray_ros.ros.codecs.markers import color, sphere_marker
from dynarray_ros.ros.codecs.stamps import ConversionError, header, time_to_ns

#: colours (r, g, b, a) of the best cluster and of the others
BEST_RGBA = (1.0, 0.1, 0.1, 0.9)
OTHER_RGBA = (1.0, 0.6, 0.1, 0.6)
#: sphere diameter (m) of a one-cell cluster, and its growth per sqrt(cell): larger clusters look larger
BASE_DIAMETER = 0.1
DIAMETER_PER_SQRT_CELL = 0.02
#: height (m) of the L_c label text
LABEL_HEIGHT = 0.12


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
