# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``microphones`` topic (visualization_msgs/MarkerArray): located wireless microphones, written and read.

One SPHERE per located microphone, ``ns`` "microphones", ``id`` = channel, ``text`` = name, header stamp =
the time of the image it was seen in, world frame; diameter (all three scales) = 3 sigma, with sigma the
isotropic 1-sigma of :func:`~dynarray_ros.core.microphone.isotropic_sigma`, so a reader gets back the sigma
the ROS-free path uses. A DELETE (``text`` = name when known) marks a microphone lost from its stamp on; a
DELETEALL forgets every microphone.
"""

from dataclasses import dataclass
from typing import Iterable, Iterator, List, Optional, Tuple

import numpy as np
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import Marker, MarkerArray

from dynarray_ros.acoustics.wireless_microphones import BAD, CLEAR, LOCATED, LOST
from dynarray_ros.core.microphone import isotropic_sigma
from dynarray_ros.ros.codecs.markers import capped, delete_marker, sphere_marker
from dynarray_ros.ros.codecs.stamps import ConversionError, time_to_ns, time_to_seconds

MICROPHONE_NS = 'microphones'
#: a sphere's diameter is this many sigmas (the 3-sigma sphere a viewer shows)
SIGMAS_PER_DIAMETER = 3.0
#: serialised bytes allowed per marker when an array's size is capped: a ``microphones`` sphere takes about
#: 250 bytes, this leaves room for long names and other publishers' fields
MARKER_BYTES = 1024


@dataclass(frozen=True)
class MicrophoneMarker:
    """
    One decoded ``microphones`` marker.

    Attributes
    ----------
    kind : str
        ``LOCATED`` (a position), ``LOST`` (DELETE of one microphone) or ``CLEAR`` (DELETEALL).
    name : str
        The marker text ('' when the publisher left it empty: then ``channel`` identifies it).
    channel : int
        The marker id.
    stamp_ns : int
        Header stamp, integer nanoseconds.
    frame_id : str
        Header frame.
    position : ndarray (3,) or None
        World position, m (None unless located).
    sigma : float
        Isotropic 1-sigma position uncertainty, m (0 unless located).

    """

    kind: str
    name: str
    channel: int
    stamp_ns: int
    frame_id: str
    position: Optional[np.ndarray] = None
    sigma: float = 0.0


def microphone_marker(name: str, channel: int, position, sigma: float, frame_id: str, stamp) -> Marker:
    """Build the SPHERE of one located microphone: ``position`` (3,) m, isotropic 1-sigma ``sigma`` m."""
    return sphere_marker(MICROPHONE_NS, int(channel), frame_id, stamp, position,
                         SIGMAS_PER_DIAMETER * float(sigma), text=str(name))


def track_markers(tracks: Iterable, frame_id: str, stamp) -> List[Marker]:
    """Build the ``microphone_marker`` of each ``(name, track)`` (with channel, position, covariance)."""
    return [microphone_marker(name, t.channel, t.position, isotropic_sigma(t.covariance), frame_id, stamp)
            for name, t in tracks]


def lost_marker(name: str, channel: int, frame_id: str, stamp) -> Marker:
    """Build the DELETE of a microphone no longer located (from ``stamp`` on)."""
    return delete_marker(MICROPHONE_NS, int(channel), frame_id, stamp, text=str(name))


def microphones_marker_array(located: Iterable, frame_id: str, lost: Iterable = ()) -> MarkerArray:
    """
    Build a ``microphones`` message.

    Parameters
    ----------
    located : iterable of (name, channel, position (3,) m, sigma m, stamp)
        Each located wireless microphone, stamped with the time of the image it was seen in.
    frame_id : str
        World frame.
    lost : iterable of (channel, stamp) or (channel, stamp, name)
        Microphones no longer located: a DELETE marker each.

    """
    out = MarkerArray()
    for name, channel, position, sigma, stamp in located:
        out.markers.append(microphone_marker(name, channel, position, sigma, frame_id, stamp))
    for entry in lost:
        channel, stamp = entry[0], entry[1]
        out.markers.append(lost_marker(entry[2] if len(entry) > 2 else '', channel, frame_id, stamp))
    return out


def decode_microphone_marker(m: Marker) -> MicrophoneMarker:
    """
    Read one marker of the ``microphones`` namespace.

    A sphere's sigma is its largest scale over ``SIGMAS_PER_DIAMETER`` (the writer's spheres are round; an
    ellipsoid from another publisher is read by its largest axis). Raises :class:`ConversionError` for a
    non-finite position or scale.
    """
    stamp_ns = time_to_ns(m.header.stamp)
    if m.action == Marker.DELETEALL:
        return MicrophoneMarker(CLEAR, m.text, int(m.id), stamp_ns, m.header.frame_id)
    if m.action == Marker.DELETE:
        return MicrophoneMarker(LOST, m.text, int(m.id), stamp_ns, m.header.frame_id)
    pos = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z], dtype=float)
    scale = np.array([m.scale.x, m.scale.y, m.scale.z], dtype=float)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(scale))):
        raise ConversionError(f'marker {m.text!r} (id {m.id}) has a non-finite position or scale')
    sigma = max(float(scale.max()), 0.0) / SIGMAS_PER_DIAMETER
    return MicrophoneMarker(LOCATED, m.text, int(m.id), stamp_ns, m.header.frame_id, pos, sigma)


def microphone_markers(msg: MarkerArray, ns: str = MICROPHONE_NS) -> Iterator[Marker]:
    """Iterate over the markers of namespace ``ns`` in a MarkerArray, in order (others are skipped)."""
    return (m for m in msg.markers if m.ns == ns)


def read_microphones(data: bytes, limit: int) -> Tuple[list, set, str]:
    """
    Read a serialised ``microphones`` MarkerArray (a raw subscription's bytes) at a bounded cost.

    An array of more than ``limit * MARKER_BYTES`` bytes is refused unread (deserialising 10 000 markers
    takes seconds); of a smaller one the first ``limit`` markers are read (`microphone_entries`). Returns
    ``(entries, stamps_ns, problem)``: ``problem`` says what was refused or ignored ('' when nothing).
    """
    if len(data) > int(limit) * MARKER_BYTES:
        return [], set(), (f'microphones MarkerArray of {len(data)} bytes refused unread: more than '
                           f'max_markers ({limit}) x {MARKER_BYTES} bytes')
    entries, stamps, ignored = microphone_entries(deserialize_message(data, MarkerArray), limit)
    return entries, stamps, (f'microphones MarkerArray: {ignored} markers beyond max_markers ({limit}) '
                             'ignored' if ignored else '')


def microphone_entries(msg: MarkerArray, limit: int, ns: str = MICROPHONE_NS) -> Tuple[list, set, int]:
    """
    Read the first ``limit`` markers of a ``microphones`` message leniently, one entry per marker.

    Returns ``(entries, stamps_ns, ignored)``: ``entries`` are the arguments of
    `acoustics.wireless_microphones.WirelessMicrophoneStore.take` (kind, text, channel, stamp s, frame and,
    when located, position (3,) m and sigma m; a marker that cannot be read is kind BAD), ``stamps_ns`` the
    set of their header stamps, ``ignored`` the markers beyond ``limit`` (not read at all: a huge array
    costs no more than ``limit`` markers).
    """
    markers, ignored = capped(msg, limit)
    entries, stamps = [], set()
    for m in microphone_markers(MarkerArray(markers=markers), ns):
        stamps.add(time_to_ns(m.header.stamp))
        try:
            d = decode_microphone_marker(m)
        except ValueError:  # a non-finite sphere: the store says so after its other checks
            entries.append((BAD, m.text, int(m.id), time_to_seconds(m.header.stamp), m.header.frame_id))
            continue
        entries.append((d.kind, m.text, int(m.id), time_to_seconds(m.header.stamp), m.header.frame_id)
                       + (() if d.position is None else (d.position, d.sigma)))
    return entries, stamps, ignored


def marker_array_to_microphones(msg: MarkerArray, ns: str = MICROPHONE_NS) -> Tuple[list, List[int]]:
    """
    Read a whole ``microphones`` message strictly (any bad marker refuses the message).

    Returns ``(located, deleted)``: ``located`` is a list of (name, channel, position (3,), sigma, stamp_ns)
    per sphere, ``deleted`` the channels of DELETE and DELETEALL markers. Raises :class:`ConversionError`.
    """
    located, deleted = [], []
    for m in microphone_markers(msg, ns):
        d = decode_microphone_marker(m)
        if d.kind == LOCATED:
            located.append((d.name, d.channel, d.position, d.sigma, d.stamp_ns))
        else:
            deleted.append(d.channel)
    return located, deleted
