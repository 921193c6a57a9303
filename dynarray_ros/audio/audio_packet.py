# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Byte layout of one audio packet: a PointCloud2 body with one FLOAT32 field per microphone channel.

The layout (the `audio` topic contract): height 1, width = number of samples, one FLOAT32 field per
channel named after its microphone, interleaved (``point_step = 4 * n_channels``, offsets 0, 4, 8, ...),
little-endian, ``is_dense`` true. This module has no ROS import: it works on the message's plain values
(field descriptions, bytes, integers) so it can be unit-tested and fuzzed without ROS.

Reading is strict about anything that would make the samples wrong (types, sizes, truncation, duplicate
names, a point_step that is not 4 bytes per field) and lenient about what can be read unambiguously:
big-endian packets are byte-swapped and accepted, fields may come in any order of offsets, fields whose
names are not microphones of the array are ignored and reported. Non-finite, constant (e.g. all-zero, a
dead receiver) and clipped channels are not errors: they are flagged per channel so the caller can leave
them out and count them.
"""

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

# sensor_msgs/PointField datatype codes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
DATATYPE_NAMES = {INT8: 'INT8', UINT8: 'UINT8', INT16: 'INT16', UINT16: 'UINT16', INT32: 'INT32',
                  UINT32: 'UINT32', FLOAT32: 'FLOAT32', FLOAT64: 'FLOAT64'}

#: default upper bound on samples per packet (about 95 s at 11025 Hz); larger packets are refused
MAX_SAMPLES = 1 << 20
#: default upper bound on fields (channels) per packet
MAX_CHANNELS = 256


class AudioPacketError(ValueError):
    """An audio packet whose layout cannot be read; the message says what is wrong."""


@dataclass(frozen=True)
class FieldSpec:
    """One PointField: ``name``, byte ``offset`` inside a point, ``datatype`` code and element ``count``."""

    name: str
    offset: int
    datatype: int = FLOAT32
    count: int = 1


@dataclass
class DecodedPacket:
    """
    The samples of one packet and what was noticed about them.

    Attributes
    ----------
    frames : ndarray, shape (n_ch, n_samples), float32
        Samples of the kept channels, in field order (non-finite values are left as they arrived).
    names : list of str, length n_ch
        Microphone name of each row of ``frames``.
    nonfinite : ndarray, shape (n_ch,), bool
        The channel holds at least one NaN or Inf sample.
    constant : ndarray, shape (n_ch,), bool
        Every sample of the channel has the same value (all-zero or stuck: no signal).
    clipped_fraction : ndarray, shape (n_ch,), float
        Fraction of the channel's samples at or beyond ``clip_level`` in magnitude.
    clipped : ndarray, shape (n_ch,), bool
        ``clipped_fraction`` is larger than ``max_clipped_fraction``.
    ignored_fields : list of str
        Fields that are not microphones of the array (only when ``expected_names`` was given); not read.
    missing_names : list of str
        Expected microphone names that the packet does not carry.
    byte_swapped : bool
        The packet was big-endian and was converted.

    """

    frames: np.ndarray
    names: List[str]
    nonfinite: np.ndarray
    constant: np.ndarray
    clipped_fraction: np.ndarray
    clipped: np.ndarray
    ignored_fields: List[str] = field(default_factory=list)
    missing_names: List[str] = field(default_factory=list)
    byte_swapped: bool = False

    @property
    def usable(self) -> np.ndarray:
        """Channels fit for localization, shape (n_ch,) bool: finite, not constant, not clipped."""
        return ~(self.nonfinite | self.constant | self.clipped)

    def problems(self) -> List[str]:
        """Human-readable notes on flagged channels, ignored fields and missing names (empty if none)."""
        notes = []
        for flag, what in ((self.nonfinite, 'NaN/Inf samples'), (self.constant, 'constant (no signal)'),
                           (self.clipped, 'clipped')):
            bad = [n for n, f in zip(self.names, flag) if f]
            if bad:
                notes.append(f'{what}: {", ".join(bad)}')
        if self.ignored_fields:
            notes.append('fields not in the array file (ignored): ' + ', '.join(self.ignored_fields))
        if self.missing_names:
            notes.append('microphones missing from the packet: ' + ', '.join(self.missing_names))
        return notes


def pack_packet(frames, channel_names: Sequence[str]) -> Tuple[List[FieldSpec], bytes, int]:
    """
    Lay out one packet.

    Parameters
    ----------
    frames : array_like, shape (n_ch, n_samples)
        Samples, converted to little-endian float32 (full scale is +-1.0).
    channel_names : sequence of str, length n_ch
        Microphone name of each row; non-empty and unique.

    Returns
    -------
    fields : list of FieldSpec
        One FLOAT32 field per channel at offsets 0, 4, 8, ...
    data : bytes
        ``n_samples * point_step`` bytes, interleaved (sample-major).
    point_step : int
        ``4 * n_ch`` bytes; ``row_step = point_step * n_samples``, ``width = n_samples``, ``height = 1``.

    """
    x = np.asarray(frames)
    if x.ndim != 2:
        raise AudioPacketError(f'frames must have shape (n_channels, n_samples), got shape {x.shape}')
    names = list(channel_names)
    if len(names) != x.shape[0]:
        raise AudioPacketError(f'{len(names)} channel names for {x.shape[0]} channels')
    if x.shape[0] == 0 or x.shape[1] == 0:
        raise AudioPacketError(f'empty packet: shape {x.shape}')
    _check_names(names)
    point_step = 4 * len(names)
    fields = [FieldSpec(n, 4 * i, FLOAT32, 1) for i, n in enumerate(names)]
    data = np.ascontiguousarray(x.T, dtype='<f4').tobytes()
    return fields, data, point_step


def _check_names(names):
    for n in names:
        if not isinstance(n, str) or not n:
            raise AudioPacketError(f'channel name {n!r} is not a non-empty string')
    seen = set()
    dup = sorted({n for n in names if n in seen or seen.add(n)})
    if dup:
        raise AudioPacketError(f'duplicate channel name(s): {", ".join(dup)}')


def _as_int(value, what):
    # message fields are ints; anything else (None, float, str from a fuzzer) is a layout error
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise AudioPacketError(f'{what} must be an integer, got {value!r}')
    return int(value)


def _field_tuple(f, i):
    try:
        name, offset, datatype, count = f.name, f.offset, f.datatype, f.count
    except AttributeError:
        raise AudioPacketError(f'field {i} is not a PointField-like object: {f!r}') from None
    if not isinstance(name, str):
        raise AudioPacketError(f'field {i} has a non-string name {name!r}')
    return (name, _as_int(offset, f'field {name!r} offset'), _as_int(datatype, f'field {name!r} datatype'),
            _as_int(count, f'field {name!r} count'))


def decode_packet(fields, data, width, height, point_step, row_step, is_bigendian,
                  expected_names: Optional[Sequence[str]] = None, max_samples: int = MAX_SAMPLES,
                  clip_level: float = 0.999, max_clipped_fraction: float = 0.01) -> DecodedPacket:
    """
    Read and check one packet.

    Parameters
    ----------
    fields : sequence of FieldSpec or sensor_msgs/PointField
        Field descriptions (anything with name, offset, datatype, count).
    data : bytes-like
        The packet body (bytes, bytearray, memoryview or array.array of unsigned bytes).
    width, height, point_step, row_step : int
        PointCloud2 geometry: width = samples, height must be 1, sizes in bytes.
    is_bigendian : bool
        Byte order of the samples; big-endian packets are byte-swapped and accepted.
    expected_names : sequence of str, optional
        Microphone names of the array. Fields with other names are ignored (``ignored_fields``); it is an
        error when no field is a known microphone. ``None`` keeps every field.
    max_samples : int
        Packets wider than this are refused (protects memory).
    clip_level : float
        Magnitude (full scale 1.0) at or above which a sample counts as clipped.
    max_clipped_fraction : float
        A channel with a larger fraction of clipped samples is flagged ``clipped``.

    Returns
    -------
    DecodedPacket

    Raises
    ------
    AudioPacketError
        Wrong or duplicate field names, no fields, non-FLOAT32 fields, point_step other than 4 bytes per
        field, fields outside or overlapping in the point, width 0 or above ``max_samples``, height other
        than 1, row_step or data size inconsistent with the geometry, truncated data.

    """
    width = _as_int(width, 'width')
    height = _as_int(height, 'height')
    point_step = _as_int(point_step, 'point_step')
    row_step = _as_int(row_step, 'row_step')
    if height != 1:
        raise AudioPacketError(f'height must be 1 (one row of samples), got {height}')
    if width <= 0:
        raise AudioPacketError(f'width (number of samples) must be positive, got {width}')
    if width > max_samples:
        raise AudioPacketError(f'width {width} samples exceeds the limit of {max_samples}')
    specs = _checked_fields(fields, point_step)
    buf = _checked_buffer(data, width, height, point_step, row_step)
    names = [s[0] for s in specs]
    keep, ignored, missing = names, [], []
    if expected_names is not None:
        known = set(expected_names)
        keep = [n for n in names if n in known]
        ignored = [n for n in names if n not in known]
        missing = [n for n in expected_names if n not in set(names)]
        if not keep:
            raise AudioPacketError(f'no field is a microphone of the array: fields {names}, '
                                   f'microphones {list(expected_names)}')
    order = '>' if is_bigendian else '<'
    offsets = {s[0]: s[1] for s in specs}
    dtype = np.dtype({'names': keep, 'formats': [order + 'f4'] * len(keep),
                      'offsets': [offsets[n] for n in keep], 'itemsize': point_step})
    points = np.frombuffer(buf, dtype=dtype, count=width)
    frames = np.empty((len(keep), width), dtype=np.float32)
    for i, n in enumerate(keep):
        frames[i] = points[n]  # converts to native byte order
    nonfinite, constant, clipped_fraction = _channel_flags(frames, clip_level)
    return DecodedPacket(frames=frames, names=list(keep), nonfinite=nonfinite, constant=constant,
                         clipped_fraction=clipped_fraction, clipped=clipped_fraction > max_clipped_fraction,
                         ignored_fields=ignored, missing_names=missing, byte_swapped=bool(is_bigendian))


def _channel_flags(frames, clip_level):
    """
    Per channel of ``frames`` (n_ch, n): (has a non-finite sample, constant, fraction clipped) arrays.

    Constant = no variation among the finite samples (a channel without any finite sample counts too);
    clipped = magnitude at or above ``clip_level``, among the finite samples.
    """
    finite = np.isfinite(frames)
    nonfinite = ~finite.all(axis=1)
    if nonfinite.any():  # statistics of the finite samples only
        hi = np.where(finite, frames, -np.inf).max(axis=1)
        lo = np.where(finite, frames, np.inf).min(axis=1)
        magnitude = np.abs(np.where(finite, frames, 0.0))
    else:                # a good packet (nearly all) needs no masked copies
        hi, lo, magnitude = frames.max(axis=1), frames.min(axis=1), np.abs(frames)
    return nonfinite, ~(hi > lo), (magnitude >= clip_level).mean(axis=1)


def _checked_fields(fields, point_step):
    """``(name, offset, datatype, count)`` of every field: unique FLOAT32 channels tiling ``point_step``."""
    try:
        specs = [_field_tuple(f, i) for i, f in enumerate(fields)]
    except TypeError:
        raise AudioPacketError(f'fields is not a sequence: {fields!r}') from None
    if not specs:
        raise AudioPacketError('packet has no fields (no channels)')
    if len(specs) > MAX_CHANNELS:
        raise AudioPacketError(f'{len(specs)} fields exceed the limit of {MAX_CHANNELS} channels')
    _check_names([s[0] for s in specs])
    for name, offset, datatype, count in specs:
        if datatype != FLOAT32:
            raise AudioPacketError(f'field {name!r} has datatype {DATATYPE_NAMES.get(datatype, datatype)}, '
                                   f'expected FLOAT32 ({FLOAT32})')
        if count != 1:
            raise AudioPacketError(f'field {name!r} has count {count}, expected 1')
    if point_step <= 0:
        raise AudioPacketError(f'point_step must be positive, got {point_step}')
    if point_step != 4 * len(specs):
        raise AudioPacketError(f'point_step inconsistent: {point_step} bytes per sample for {len(specs)} '
                               f'FLOAT32 fields (expected {4 * len(specs)}; wrong channel count?)')
    spans = sorted((s[1], s[0]) for s in specs)
    for (off, name), (next_off, next_name) in zip(spans, spans[1:] + [(point_step, None)]):
        if off < 0:
            raise AudioPacketError(f'field {name!r} has negative offset {off}')
        if off + 4 > next_off:
            where = (f'overlaps field {next_name!r}' if next_name
                     else f'does not fit in point_step {point_step}')
            raise AudioPacketError(f'point_step inconsistent: field {name!r} at offset {off} {where}')
    return specs


def _checked_buffer(data, width, height, point_step, row_step):
    """Return ``data`` as a byte memoryview, checked to be ``row_step * height`` bytes long."""
    if row_step < width * point_step:
        raise AudioPacketError(f'row_step {row_step} is smaller than width*point_step = '
                               f'{width * point_step}')
    try:
        buf = memoryview(data).cast('B')
    except (TypeError, ValueError):
        raise AudioPacketError(f'data is not a byte buffer ({type(data).__name__})') from None
    expected_bytes = row_step * height
    if len(buf) < expected_bytes:
        raise AudioPacketError(f'truncated data: {len(buf)} bytes, expected row_step*height = '
                               f'{expected_bytes}')
    if len(buf) > expected_bytes:
        raise AudioPacketError(f'data has {len(buf)} bytes, more than row_step*height = {expected_bytes}')
    return buf


def unpack_packet(fields, data, width, height, point_step, row_step, is_bigendian,
                  expected_names: Optional[Sequence[str]] = None,
                  max_samples: int = MAX_SAMPLES) -> Tuple[np.ndarray, List[str]]:
    """
    Read one packet: ``(frames (n_ch, n_samples) float32, names)``.

    The short form of :func:`decode_packet` (same parameters and errors) for callers that do not need the
    per-channel flags.
    """
    p = decode_packet(fields, data, width, height, point_step, row_step, is_bigendian,
                      expected_names=expected_names, max_samples=max_samples)
    return p.frames, p.names
