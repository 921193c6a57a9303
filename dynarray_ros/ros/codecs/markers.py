# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Marker primitives the marker-array codecs build on: a coloured SPHERE, a DELETE, a capped read."""

from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

from dynarray_ros.ros.codecs.stamps import header


def color(rgba) -> ColorRGBA:
    """``std_msgs/ColorRGBA`` of (r, g, b, a) in [0, 1]."""
    r, g, b, a = (float(v) for v in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def sphere_marker(ns: str, marker_id: int, frame_id: str, stamp, position, diameter: float,
                  rgba=(0.1, 0.6, 1.0, 0.8), text: str = '') -> Marker:
    """Build a SPHERE marker of ``diameter`` (m) at ``position`` (3,) m in ``frame_id``."""
    x, y, z = (float(v) for v in position)
    d = float(diameter)
    m = Marker(header=header(stamp, frame_id), ns=ns, id=int(marker_id), type=Marker.SPHERE,
               action=Marker.ADD, text=text, color=color(rgba), frame_locked=False)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = d
    return m


def delete_marker(ns: str, marker_id: int, frame_id: str, stamp, text: str = '') -> Marker:
    """Build a DELETE marker for ``(ns, marker_id)``; ``text`` names what it deletes."""
    return Marker(header=header(stamp, frame_id), ns=ns, id=int(marker_id), action=Marker.DELETE, text=text)


def capped(msg, limit: int):
    """Return ``(the first limit markers of a MarkerArray, how many more it has)``: the read's cost bound."""
    markers = msg.markers
    n = len(markers)
    return (list(markers[:limit]) if n > limit else list(markers)), max(0, n - int(limit))
