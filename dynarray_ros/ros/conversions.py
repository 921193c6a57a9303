# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
ROS message <-> numpy conversions used by every node.

Byte-level work is delegated to the ROS-free core (``audio_packet``, ``image_encoding``) so it can be
fuzzed without ROS; this module only moves values between messages and arrays. Every reader raises one of
the project's error classes (:class:`~dynarray_ros.audio.audio_packet.AudioPacketError`,
:class:`~dynarray_ros.vision.image_encoding.ImageEncodingError`, :class:`ConversionError`) with a message that
names the problem, so a node callback can catch it, warn, count it and carry on.

Times: ``builtin_interfaces/Time`` <-> integer nanoseconds is exact; float seconds are only used where a
caller wants them (a float64 holds today's epoch seconds to about 0.2 us). Every ``stamp`` argument of the
builders may be a ``builtin_interfaces/Time``, an ``rclpy.time.Time``, a Python/numpy **integer of
nanoseconds** or a **float of seconds**.
"""

import math
from typing import Iterable, List, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from dynarray_ros.audio.audio_packet import decode_packet, DecodedPacket, MAX_SAMPLES, pack_packet
from dynarray_ros.core.diagnostics import StatusReport
from dynarray_ros.core.geometry import normalize_quaternion, Transform
from dynarray_ros.vision.image_encoding import decode_image, DecodedImage

NS_PER_S = 1_000_000_000


class ConversionError(ValueError):
    """A message whose content cannot be converted (e.g. NaN pose, negative time); names the problem."""


# ----------------------------------------------------------------------------------------------- time

def time_to_ns(stamp) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (or anything with ``sec``/``nanosec``)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds ``ns`` >= 0 (exact)."""
    ns = int(ns)
    if ns < 0:
        raise ConversionError(f'time {ns} ns is negative; builtin_interfaces/Time cannot hold it')
    sec, nanosec = divmod(ns, NS_PER_S)
    if sec >= 2 ** 31:
        raise ConversionError(f'time {sec} s does not fit in builtin_interfaces/Time (int32 seconds)')
    return Time(sec=sec, nanosec=nanosec)


def time_to_seconds(stamp) -> float:
    """Float seconds of a Time message (the integer seconds and nanoseconds are added in that order)."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def seconds_to_time(seconds: float) -> Time:
    """
    ``builtin_interfaces/Time`` of ``seconds`` >= 0, rounded to the nearest nanosecond.

    The whole and fractional seconds are split before scaling, so no precision beyond the float's own is
    lost: ``time_to_seconds(seconds_to_time(s)) == s`` to within the float's resolution.
    """
    if not math.isfinite(seconds):
        raise ConversionError(f'time {seconds} s is not finite')
    whole = math.floor(seconds)
    return ns_to_time(int(whole) * NS_PER_S + round((seconds - whole) * NS_PER_S))


def _header(stamp, frame_id: str) -> Header:
    if isinstance(stamp, Time):
        msg_stamp = stamp
    elif hasattr(stamp, 'to_msg'):
        msg_stamp = stamp.to_msg()  # rclpy.time.Time
    elif isinstance(stamp, (int, np.integer)):
        msg_stamp = ns_to_time(stamp)  # integer nanoseconds
    else:
        msg_stamp = seconds_to_time(float(stamp))
    return Header(stamp=msg_stamp, frame_id=frame_id)


# ----------------------------------------------------------------------------------------------- audio

def audio_to_pointcloud2(frames, channel_names: Sequence[str], stamp, frame_id: str) -> PointCloud2:
    """
    Build one ``audio`` packet.

    Parameters
    ----------
    frames : array_like, shape (n_ch, n_samples)
        Samples (full scale +-1.0), sent as little-endian float32.
    channel_names : sequence of str, length n_ch
        Microphone names (the field names).
    stamp : builtin_interfaces/Time, int or float
        Acquisition time of the first sample: a Time message, integer nanoseconds or float seconds.
    frame_id : str
        The base frame.

    """
    fields, data, step = pack_packet(frames, channel_names)
    n = len(data) // step
    msg = PointCloud2(header=_header(stamp, frame_id), height=1, width=n, is_bigendian=False,
                      point_step=step, row_step=step * n, is_dense=True)
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in fields]
    msg.data = data
    return msg


def pointcloud2_to_audio(msg: PointCloud2, expected_names: Optional[Sequence[str]] = None,
                         max_samples: int = MAX_SAMPLES) -> DecodedPacket:
    """
    Read an ``audio`` packet: :func:`~dynarray_ros.audio.audio_packet.decode_packet` on the message's values.

    Raises
    ------
    AudioPacketError
        With the reason (wrong names, types, sizes, truncated data, ...).

    """
    return decode_packet(msg.fields, msg.data, msg.width, msg.height, msg.point_step, msg.row_step,
                         msg.is_bigendian, expected_names=expected_names, max_samples=max_samples)


# ----------------------------------------------------------------------------------------------- camera

def image_to_gray(msg, demosaic_method: str = 'edge_aware') -> DecodedImage:
    """
    Decode a ``sensor_msgs/Image`` with :func:`~dynarray_ros.vision.image_encoding.decode_image`.

    Returns ``DecodedImage`` (``gray`` (h, w) uint8, ``color_bgr`` (h, w, 3) uint8 or None); raises
    ``ImageEncodingError`` for unknown encodings, bad sizes or truncated data.
    """
    return decode_image(msg.data, msg.width, msg.height, msg.step, msg.encoding,
                        is_bigendian=bool(msg.is_bigendian), demosaic_method=demosaic_method)


def camera_info_to_dict(msg) -> dict:
    """
    Plain dict of a ``sensor_msgs/CameraInfo`` for ``CameraModel.from_camera_info``.

    Keys: ``width``, ``height`` (px), ``k`` (9,), ``d`` (n,), ``r`` (9,), ``p`` (12,) as float lists,
    ``distortion_model``, ``frame_id``, ``stamp_ns`` (int).
    """
    return {'width': int(msg.width), 'height': int(msg.height),
            'k': [float(v) for v in msg.k], 'd': [float(v) for v in msg.d],
            'r': [float(v) for v in msg.r], 'p': [float(v) for v in msg.p],
            'distortion_model': str(msg.distortion_model), 'frame_id': str(msg.header.frame_id),
            'stamp_ns': time_to_ns(msg.header.stamp)}


# ----------------------------------------------------------------------------------------------- odometry

def odometry_to_transform(msg) -> Tuple[int, Transform]:
    """
    ``(stamp_ns, T_world_base)`` of a ``nav_msgs/Odometry``.

    The pose maps base-frame points into the world (header) frame. Raises :class:`ConversionError` for
    non-finite values and quaternions that are not (nearly) unit.
    """
    p = msg.pose.pose.position
    q = msg.pose.pose.orientation
    position = np.array([p.x, p.y, p.z], dtype=float)
    if not np.all(np.isfinite(position)):
        raise ConversionError(f'odometry position is not finite: {position.tolist()}')
    try:
        quat = normalize_quaternion([q.x, q.y, q.z, q.w])
    except ValueError as exc:
        raise ConversionError(f'odometry orientation: {exc}') from None
    return time_to_ns(msg.header.stamp), Transform.from_pose(position, quat)


# ----------------------------------------------------------------------------------------------- markers

def _color(rgba) -> ColorRGBA:
    r, g, b, a = (float(v) for v in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def sphere_marker(ns: str, marker_id: int, frame_id: str, stamp, position, diameter: float,
                  rgba=(0.1, 0.6, 1.0, 0.8), text: str = '') -> Marker:
    """Build a SPHERE marker of ``diameter`` (m) at ``position`` (3,) m in ``frame_id``."""
    x, y, z = (float(v) for v in position)
    d = float(diameter)
    m = Marker(header=_header(stamp, frame_id), ns=ns, id=int(marker_id), type=Marker.SPHERE,
               action=Marker.ADD, text=text, color=_color(rgba), frame_locked=False)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = d
    return m


def delete_marker(ns: str, marker_id: int, frame_id: str, stamp) -> Marker:
    """Build a DELETE marker for ``(ns, marker_id)``."""
    return Marker(header=_header(stamp, frame_id), ns=ns, id=int(marker_id), action=Marker.DELETE)


def microphones_marker_array(located: Iterable, frame_id: str, lost: Iterable = ()) -> MarkerArray:
    """
    Build the ``microphones`` topic message.

    Parameters
    ----------
    located : iterable of (name, channel, position (3,) m, sigma m, stamp)
        Each located wireless microphone: one SPHERE, ``ns`` "microphones", ``id`` = channel,
        ``text`` = name, scale = 3 sigma, stamped with the time of the image it was seen in.
    frame_id : str
        World frame.
    lost : iterable of (channel, stamp)
        Microphones no longer located: a DELETE marker each.

    """
    out = MarkerArray()
    for name, channel, position, sigma, stamp in located:
        out.markers.append(sphere_marker('microphones', channel, frame_id, stamp, position,
                                         3.0 * float(sigma), text=str(name)))
    for channel, stamp in lost:
        out.markers.append(delete_marker('microphones', channel, frame_id, stamp))
    return out


def marker_array_to_microphones(msg: MarkerArray, ns: str = 'microphones') -> Tuple[list, list]:
    """
    Read a ``microphones`` MarkerArray back.

    Returns ``(located, deleted)``: ``located`` is a list of (name, channel, position (3,), sigma, stamp_ns)
    for ADD/MODIFY spheres (sigma = scale.x / 3), ``deleted`` a list of channels. Markers of other
    namespaces are skipped. Raises :class:`ConversionError` for non-finite positions or scales.
    """
    located, deleted = [], []
    for m in msg.markers:
        if m.ns != ns:
            continue
        if m.action in (Marker.DELETE, Marker.DELETEALL):
            deleted.append(int(m.id))
            continue
        pos = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z], dtype=float)
        if not np.all(np.isfinite(pos)) or not math.isfinite(m.scale.x):
            raise ConversionError(f'marker {m.text!r} (id {m.id}) has a non-finite position or scale')
        located.append((m.text, int(m.id), pos, m.scale.x / 3.0, time_to_ns(m.header.stamp)))
    return located, deleted


def sources_marker_array(clusters: Sequence, frame_id: str, stamp, max_diameter: float = 1.0) -> MarkerArray:
    """
    Build the ``sources`` topic: DELETEALL, then per cluster a sphere and a text with its L_c.

    ``clusters`` are ``SourceCluster``-like (``centroid`` (3,) m, ``log_likelihood``, ``n_cells``), best
    first; the best is red, the others orange; sphere diameter grows with the cluster size (cells).
    """
    out = MarkerArray()
    out.markers.append(Marker(header=_header(stamp, frame_id), ns='sources', action=Marker.DELETEALL))
    for i, c in enumerate(clusters):
        diameter = min(max_diameter, 0.1 + 0.02 * math.sqrt(max(int(c.n_cells), 0)))
        rgba = (1.0, 0.1, 0.1, 0.9) if i == 0 else (1.0, 0.6, 0.1, 0.6)
        out.markers.append(sphere_marker('sources', 2 * i, frame_id, stamp, c.centroid, diameter, rgba))
        label = Marker(header=_header(stamp, frame_id), ns='sources', id=2 * i + 1,
                       type=Marker.TEXT_VIEW_FACING, action=Marker.ADD, text=f'L={c.log_likelihood:.1f}',
                       color=_color((1.0, 1.0, 1.0, 1.0)))
        x, y, z = (float(v) for v in c.centroid)
        label.pose.position.x, label.pose.position.y, label.pose.position.z = x, y, z + diameter
        label.pose.orientation.w = 1.0
        label.scale.z = 0.12
        out.markers.append(label)
    return out


def point_stamped(position, frame_id: str, stamp) -> PointStamped:
    """Build a ``geometry_msgs/PointStamped`` at ``position`` (3,) m."""
    x, y, z = (float(v) for v in position)
    return PointStamped(header=_header(stamp, frame_id), point=Point(x=x, y=y, z=z))


# ----------------------------------------------------------------------------------------------- grid cloud

_XYZI = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
         for i, n in enumerate(('x', 'y', 'z', 'intensity'))]


def evidence_cloud(points, intensity, frame_id: str, stamp) -> PointCloud2:
    """
    Build the ``evidence_grid`` topic: one point per cell, FLOAT32 fields x, y, z (m) and intensity.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Cell centres, m, in ``frame_id``.
    intensity : array_like, shape (n,)
        Per cell value (the probability) that rviz colours by.
    frame_id : str
        World frame.
    stamp : Time, int ns or float s
        Time of the last evidence update.

    """
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    val = np.asarray(intensity, dtype=np.float32).reshape(-1)
    if len(val) != len(pts):
        raise ConversionError(f'{len(pts)} points but {len(val)} intensities')
    rec = np.empty(len(pts), dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4')])
    rec['x'], rec['y'], rec['z'] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec['intensity'] = val
    msg = PointCloud2(header=_header(stamp, frame_id), height=1, width=len(pts), is_bigendian=False,
                      point_step=16, row_step=16 * len(pts),
                      is_dense=bool(np.isfinite(pts).all() and np.isfinite(val).all()))
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in _XYZI]
    msg.data = rec.tobytes()
    return msg


# numpy structured dtypes hold their itemsize in a C int
_MAX_POINT_STEP = 2**31 - 1


def cloud_fields(msg: PointCloud2, names: Sequence[str]) -> np.ndarray:
    """
    Read FLOAT32 fields ``names`` of a one-row (or unordered) PointCloud2 as an (n_points, len(names)) array.

    Raises :class:`ConversionError` when a field is missing, not FLOAT32, or the data is truncated.
    """
    by_name = {f.name: f for f in msg.fields}
    offsets = []
    for n in names:
        f = by_name.get(n)
        if f is None:
            raise ConversionError(f'point cloud has no field {n!r} (fields: {sorted(by_name)})')
        if f.datatype != PointField.FLOAT32 or f.offset + 4 > msg.point_step:
            raise ConversionError(f'point cloud field {n!r} is not a FLOAT32 inside point_step')
        offsets.append(f.offset)
    count = int(msg.width) * int(msg.height)
    if msg.point_step > _MAX_POINT_STEP:
        raise ConversionError(f'point cloud point_step {msg.point_step} bytes is implausibly large '
                              f'(limit {_MAX_POINT_STEP})')
    if msg.point_step <= 0 or len(msg.data) < count * msg.point_step:
        raise ConversionError(f'point cloud data truncated: {len(msg.data)} bytes for {count} points')
    fmt = ('>' if msg.is_bigendian else '<') + 'f4'
    dtype = np.dtype({'names': list(names), 'formats': [fmt] * len(names), 'offsets': offsets,
                      'itemsize': msg.point_step})
    rec = np.frombuffer(memoryview(msg.data).cast('B'), dtype=dtype, count=count)
    if not count:
        return np.zeros((0, len(names)))
    return np.stack([rec[n].astype(np.float64) for n in names], axis=1)


# ----------------------------------------------------------------------------------------------- diagnostics

def diagnostic_array(reports: Sequence[StatusReport], stamp) -> DiagnosticArray:
    """Build a ``diagnostic_msgs/DiagnosticArray`` of ``core.diagnostics.StatusReport`` s."""
    msg = DiagnosticArray(header=_header(stamp, ''))
    for r in reports:
        msg.status.append(DiagnosticStatus(
            level=bytes([int(r.level)]), name=r.name, message=r.message, hardware_id=r.hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in r.values]))
    return msg


def diagnostic_values(status: DiagnosticStatus) -> dict:
    """Key/values of a ``DiagnosticStatus`` as a dict (for tests and monitoring tools)."""
    return {kv.key: kv.value for kv in status.values}


def names_of(msg: PointCloud2) -> List[str]:
    """Field names of a PointCloud2, in order."""
    return [f.name for f in msg.fields]
