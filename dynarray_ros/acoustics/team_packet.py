# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Byte layout of one team-evidence message: a robot's log-odds contributions to the shared evidence grid.

A message is either an *increment* (one entry: the log-odds a robot added over one interval) or a
*snapshot* (one entry per robot session it holds: that session's cumulative log-odds through a sequence
number), for one grid (its ``GridSignature``). All integers and floats little-endian::

    header   magic b'DYTE', version u8 (1), kind u8 (0 increment, 1 snapshot), n_entries u16,
             frame (u8 length + UTF-8), grid min 3 x f64 (m), shape 3 x u32, resolution f64 (m)
    entry    robot id (u8 length + UTF-8), session u64, seq u64, n_included u64 (increments the values
             contain: 1 for an increment), stamp_start f64, stamp_end f64 (s, informative), bits u8 (8 or
             16), scale f64 (value = integer * scale), payload length u32, payload: zlib of the n_cells
             signed integers in grid order, n_tables u16, then per floor-reflection table: seq u64
             (the increment it came with), group u32 (its geometry: the pairs of one packet),
             pos_a 3 x f64, pos_b 3 x f64 (m), max_delay f64 (s), scale f64, n_table u32, payload
             length u32, payload: zlib of n_table int8

The floor-reflection tables are a pair's GCC-PHAT energy summed over the packets of one microphone
geometry (``acoustics.floor_reflection``), which the receivers add to their own floor store: they score
sub-cell positions and floor images, and a team-mate's geometries are what a single robot lacks.

The values are quantized with a per-entry scale: the sender's fixed step, or more when the largest
magnitude needs it (it maps to the largest integer), so the error per cell is at most ``scale / 2``.
``quantized`` is what the sender applies before it counts a contribution as published, so sender and
receivers hold the same numbers, and ``encode`` keeps such values exactly (their scale is kept when it
is at least the peak's). This module has no ROS import
(the ``ros.codecs.team_evidence`` codec carries the bytes in a std_msgs/UInt8MultiArray).
"""

from dataclasses import dataclass
import math
import struct
from typing import List, Tuple
import zlib

import numpy as np

from dynarray_ros.core.spatial_grid import GridSpec

MAGIC = b'DYTE'
VERSION = 1
INCREMENT, SNAPSHOT = 0, 1
KINDS = (INCREMENT, SNAPSHOT)
#: integer widths a payload may use: increments need 8 bits (error feedback at the sender keeps the
#: cumulative error below half a step), cumulative snapshots 16 (they span the whole run's range)
BITS = (8, 16)
#: refuse messages claiming more cells than this (a 600 x 600 x 300 grid): bounds the decompression
MAX_CELLS = 108_000_000
#: robot sessions per snapshot message, at most (the u16 field)
MAX_ENTRIES = 65535
# zlib level: 6 is zlib's default trade-off; 9 saved under 2 % on evidence increments for twice the time
_ZLIB_LEVEL = 6
_HEADER = struct.Struct('<4sBBH')
_GRID = struct.Struct('<3d3Id')
_ENTRY = struct.Struct('<QQQddBdI')
_TABLE = struct.Struct('<QI7dd2I')
_COUNT = struct.Struct('<H')
#: floor tables per entry, at most (the u16 field)
MAX_TABLES = 65535
#: refuse tables longer than this (a 0.3 s span at 48 kHz, oversampled 4 times)
MAX_TABLE = 1 << 16


class TeamPacketError(ValueError):
    """A team-evidence message whose bytes cannot be read; the message says what is wrong."""


@dataclass(frozen=True)
class GridSignature:
    """The grid of a contribution: world ``frame``, ``origin`` (min corner, m), ``shape``, m per cell."""

    frame: str
    origin: Tuple[float, float, float]
    shape: Tuple[int, int, int]
    resolution: float

    @classmethod
    def of(cls, grid: GridSpec, frame: str) -> 'GridSignature':
        """Signature of ``grid`` in world frame ``frame``."""
        return cls(str(frame), tuple(float(v) for v in grid.min), tuple(int(v) for v in grid.shape),
                   float(grid.resolution))

    @property
    def n_cells(self) -> int:
        """Cells of the grid."""
        return int(np.prod(self.shape))

    def mismatch(self, other: 'GridSignature') -> str:
        """Why ``other`` is a different grid ('' when it is this one; origins compared to 1 um)."""
        if other.frame != self.frame:
            return f'frame {other.frame!r} is not {self.frame!r}'
        if tuple(other.shape) != tuple(self.shape):
            return f'shape {tuple(other.shape)} is not {tuple(self.shape)}'
        if not math.isclose(other.resolution, self.resolution, rel_tol=1e-9):
            return f'resolution {other.resolution:g} m is not {self.resolution:g} m'
        if max(abs(a - b) for a, b in zip(other.origin, self.origin)) > 1e-6:
            return f'origin {tuple(other.origin)} is not {tuple(self.origin)}'
        return ''


@dataclass(frozen=True)
class FloorTable:
    """
    One pair's summed GCC-PHAT table of one geometry, as ``floor_reflection.FloorReflection.add`` takes it.

    ``seq``: the increment it came with; ``group``: its geometry within the entry (the tables of one group
    are the pairs of one microphone geometry, added to a store together); ``pos_a``, ``pos_b`` (3,) m;
    the table (n_table,) float32 samples the delays ``[-max_delay, max_delay]`` s regularly; ``n_table``
    is its length (the store reads it).
    """

    seq: int
    group: int
    pos_a: np.ndarray
    pos_b: np.ndarray
    max_delay: float
    table: np.ndarray

    @property
    def n_table(self) -> int:
        """Entries of the table."""
        return int(len(self.table))


@dataclass(frozen=True)
class TeamEntry:
    """
    One robot session's log-odds: an increment over an interval or the cumulative through ``seq``.

    Attributes
    ----------
    robot_id : str
    session : int
        Random per start of the robot (a restarted robot is a new session), 0 .. 2**64 - 1.
    seq : int
        Sequence number of the increment (a snapshot: of the last increment it includes), from 0.
    n_included : int
        Increments the values contain (1 for an increment; a snapshot: how many of 0 .. seq).
    stamp_start, stamp_end : float
        Packet stamps the values cover, s (informative only: contributions apply on arrival).
    values : ndarray (n_cells,) float32
        Log-odds in grid order (quantized: integer multiples of ``scale``).
    bits : int
        Integer width in the payload (8 or 16).
    floor : tuple of FloorTable
        Floor-reflection tables of the geometries the values were measured with.
    scale : float
        Quantization step of the values (``quantize``'s ``step``; 0: from their peak).

    """

    robot_id: str
    session: int
    seq: int
    n_included: int
    stamp_start: float
    stamp_end: float
    values: np.ndarray
    bits: int = 8
    floor: tuple = ()
    scale: float = 0.0


@dataclass(frozen=True)
class TeamMessage:
    """A decoded message: ``kind`` (INCREMENT or SNAPSHOT), its grid ``signature`` and ``entries``."""

    kind: int
    signature: GridSignature
    entries: List[TeamEntry]


def quantize(values, bits: int, step: float = 0.0):
    """
    Integers (n,) int8/int16 and the scale of ``values`` (n,) with ``bits`` 8 or 16: ``values ~ q * scale``.

    The scale is ``step`` (> 0) unless the largest magnitude needs more (it maps to the largest integer);
    ``step`` 0: always that. All-zero values get scale ``step``.
    """
    if bits not in BITS:
        raise ValueError(f'bits must be one of {BITS}, got {bits}')
    v = np.asarray(values, dtype=np.float64)
    top = (1 << (bits - 1)) - 1
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    if not math.isfinite(peak):
        raise ValueError('values contain NaN or Inf')
    dtype = np.int8 if bits == 8 else np.int16
    scale = max(float(step), peak / top)
    if scale == 0.0:
        return np.zeros(v.shape, dtype), 0.0
    return np.clip(np.rint(v / scale), -top, top).astype(dtype), scale


def dequantize(q, scale: float) -> np.ndarray:
    """Values (n,) float32 of integers ``q`` (n,) at ``scale``."""
    return (np.asarray(q, dtype=np.float32) * np.float32(scale)).astype(np.float32)


def quantized(values, bits: int, step: float = 0.0) -> np.ndarray:
    """``values`` (n,) as a receiver decodes them (``quantize`` arguments): float32 multiples of a scale."""
    return dequantize(*quantize(values, bits, step))


def _text(s: str) -> bytes:
    b = s.encode('utf-8')
    if len(b) > 255:
        raise ValueError(f'text longer than 255 bytes: {s[:40]!r}...')
    return bytes([len(b)]) + b


def floor_groups(tables):
    """Split the tables of an entry into geometries: list of lists of FloorTable (by ``seq``, ``group``)."""
    out = []
    for t in tables:
        if out and (out[-1][0].seq, out[-1][0].group) == (t.seq, t.group):
            out[-1].append(t)
        else:
            out.append([t])
    return out


def encode(message: TeamMessage) -> bytes:
    """Bytes of ``message`` (layout in the module docstring); ValueError for values that do not fit."""
    sig = message.signature
    if message.kind not in KINDS:
        raise ValueError(f'kind must be one of {KINDS}, got {message.kind}')
    if not 1 <= len(message.entries) <= MAX_ENTRIES:
        raise ValueError(f'a message holds 1 .. {MAX_ENTRIES} entries, got {len(message.entries)}')
    parts = [_HEADER.pack(MAGIC, VERSION, message.kind, len(message.entries)), _text(sig.frame),
             _GRID.pack(*sig.origin, *sig.shape, sig.resolution)]
    for e in message.entries:
        if np.shape(e.values) != (sig.n_cells,):
            raise ValueError(f'entry of {e.robot_id!r}: {np.size(e.values)} values for {sig.n_cells} cells')
        q, scale = quantize(e.values, e.bits, e.scale)
        payload = zlib.compress(q.astype(q.dtype.newbyteorder('<')).tobytes(), _ZLIB_LEVEL)
        parts += [_text(e.robot_id), _ENTRY.pack(e.session, e.seq, e.n_included, e.stamp_start, e.stamp_end,
                                                 e.bits, scale, len(payload)), payload]
        parts += _floor_bytes(e.floor)
    return b''.join(parts)


def _floor_bytes(tables) -> list:
    if len(tables) > MAX_TABLES:
        raise ValueError(f'{len(tables)} floor tables in one entry (at most {MAX_TABLES})')
    parts = [_COUNT.pack(len(tables))]
    for t in tables:
        q, scale = quantize(t.table, 8)
        payload = zlib.compress(q.tobytes(), _ZLIB_LEVEL)
        geometry = (*np.asarray(t.pos_a, float), *np.asarray(t.pos_b, float), t.max_delay)
        parts += [_TABLE.pack(t.seq, t.group, *geometry, scale, len(q), len(payload)), payload]
    return parts


class _Reader:
    """Bounds-checked reads from a bytes object."""

    def __init__(self, data: bytes):
        self.data = bytes(data)
        self.at = 0

    def take(self, n: int, what: str) -> bytes:
        if self.at + n > len(self.data):
            raise TeamPacketError(f'truncated at {what}: need {n} bytes at offset {self.at}, '
                                  f'have {len(self.data) - self.at}')
        out = self.data[self.at:self.at + n]
        self.at += n
        return out

    def unpack(self, layout: struct.Struct, what: str):
        return layout.unpack(self.take(layout.size, what))

    def text(self, what: str) -> str:
        n = self.take(1, what)[0]
        try:
            return self.take(n, what).decode('utf-8')
        except UnicodeDecodeError:
            raise TeamPacketError(f'{what} is not UTF-8') from None


def _signature(r: _Reader) -> GridSignature:
    frame = r.text('frame')
    *origin, nx, ny, nz, res = r.unpack(_GRID, 'grid')
    sig = GridSignature(frame, tuple(origin), (nx, ny, nz), res)
    if not (all(math.isfinite(v) for v in origin) and math.isfinite(res) and res > 0):
        raise TeamPacketError(f'grid origin {tuple(origin)} / resolution {res} not finite and positive')
    if not 0 < sig.n_cells <= MAX_CELLS:
        raise TeamPacketError(f'grid of {sig.n_cells} cells (1 .. {MAX_CELLS} accepted)')
    return sig


def _inflate(payload: bytes, expected: int, what: str) -> bytes:
    """Decompress ``payload`` to exactly ``expected`` bytes, never inflating more than one byte beyond."""
    z = zlib.decompressobj()
    try:
        raw = z.decompress(payload, expected + 1)
    except zlib.error as err:
        raise TeamPacketError(f'{what}: payload does not decompress ({err})') from None
    if len(raw) != expected or z.unconsumed_tail:
        raise TeamPacketError(f'{what}: payload holds {len(raw)} bytes or more, expected {expected}')
    return raw


def _entry(r: _Reader, n_cells: int) -> TeamEntry:
    robot = r.text('robot id')
    session, seq, n_included, t0, t1, bits, scale, n_payload = r.unpack(_ENTRY, 'entry')
    if bits not in BITS:
        raise TeamPacketError(f'entry of {robot!r}: {bits}-bit values (known: {BITS})')
    if not (math.isfinite(scale) and scale >= 0):
        raise TeamPacketError(f'entry of {robot!r}: scale {scale} is not finite and >= 0')
    raw = _inflate(r.take(n_payload, 'payload'), n_cells * bits // 8, f'entry of {robot!r}')
    q = np.frombuffer(raw, dtype='<i1' if bits == 8 else '<i2')
    floor = tuple(_floor_table(r, robot) for _ in range(r.unpack(_COUNT, 'floor table count')[0]))
    return TeamEntry(robot, session, seq, n_included, t0, t1, dequantize(q, scale), bits, floor, scale)


def _floor_table(r: _Reader, robot: str) -> FloorTable:
    seq, group, *geometry, scale, n_table, n_payload = r.unpack(_TABLE, 'floor table')
    values = np.array(geometry[:7])
    if not (np.all(np.isfinite(values)) and values[6] > 0 and math.isfinite(scale) and scale >= 0):
        raise TeamPacketError(f'floor table of {robot!r}: positions, max_delay or scale not finite')
    if not 2 <= n_table <= MAX_TABLE:
        raise TeamPacketError(f'floor table of {robot!r}: {n_table} entries (2 .. {MAX_TABLE} accepted)')
    raw = _inflate(r.take(n_payload, 'floor table payload'), n_table, f'floor table of {robot!r}')
    return FloorTable(seq, group, values[:3], values[3:6], float(values[6]),
                      dequantize(np.frombuffer(raw, dtype='<i1'), scale))


def decode(data: bytes) -> TeamMessage:
    """Read the bytes of one message; TeamPacketError says what is wrong with bad ones."""
    r = _Reader(data)
    magic, version, kind, n_entries = r.unpack(_HEADER, 'header')
    if magic != MAGIC:
        raise TeamPacketError(f'not a team-evidence message (magic {magic!r})')
    if version != VERSION:
        raise TeamPacketError(f'team-evidence layout version {version} (this build reads {VERSION})')
    if kind not in KINDS:
        raise TeamPacketError(f'unknown message kind {kind}')
    sig = _signature(r)
    if n_entries < 1 or (kind == INCREMENT and n_entries != 1):
        raise TeamPacketError(f'{n_entries} entries in a message of kind {kind}')
    entries = [_entry(r, sig.n_cells) for _ in range(n_entries)]
    if r.at != len(r.data):
        raise TeamPacketError(f'{len(r.data) - r.at} bytes after the last entry')
    return TeamMessage(kind, sig, entries)
