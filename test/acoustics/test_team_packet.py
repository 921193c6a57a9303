# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The team-evidence byte layout: round trip, quantization error, refusal of bad bytes."""

import struct
import zlib

import numpy as np
import pytest

from dynarray_ros.acoustics.team_packet import (decode, encode, GridSignature, INCREMENT, quantize,
                                                quantized, SNAPSHOT, TeamEntry, TeamMessage,
                                                TeamPacketError)
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.1)
SIG = GridSignature.of(GRID, 'map')


def _message(kind=INCREMENT, n_entries=1, bits=8, seed=0):
    rng = np.random.default_rng(seed)
    entries = [TeamEntry(f'robot{i}', 2**63 + i, 7 + i, 1, 10.0, 11.0,
                         rng.normal(0, 5, SIG.n_cells).astype(np.float32), bits) for i in range(n_entries)]
    return TeamMessage(kind, SIG, entries)


@pytest.mark.parametrize('bits', [8, 16])
def test_round_trip_keeps_everything_within_half_a_step(bits):
    m = _message(SNAPSHOT, 3, bits)
    out = decode(encode(m))
    assert out.kind == SNAPSHOT and out.signature == SIG and len(out.entries) == 3
    for a, b in zip(m.entries, out.entries):
        assert (b.robot_id, b.session, b.seq, b.n_included, b.stamp_start, b.stamp_end, b.bits) == \
               (a.robot_id, a.session, a.seq, a.n_included, a.stamp_start, a.stamp_end, a.bits)
        step = np.abs(a.values).max() / ((1 << (bits - 1)) - 1)
        # half a step, plus float32 rounding of the product
        assert np.abs(b.values - a.values).max() <= step / 2 + 1e-6 * np.abs(a.values).max()


def test_quantized_values_survive_the_layout_exactly():
    """What the sender counts as published is what a receiver decodes."""
    v = quantized(np.random.default_rng(1).normal(0, 3, SIG.n_cells), 8)
    m = TeamMessage(INCREMENT, SIG, [TeamEntry('a', 1, 0, 1, 0.0, 1.0, v)])
    np.testing.assert_array_equal(decode(encode(m)).entries[0].values, v)


def test_zero_values_and_signature_mismatch_reasons():
    q, scale = quantize(np.zeros(4), 8)
    assert scale == 0.0 and not q.any()
    other = GridSignature.of(GRID, 'odom')
    assert 'frame' in SIG.mismatch(other)
    assert 'resolution' in SIG.mismatch(GridSignature('map', SIG.origin, SIG.shape, 0.2))
    assert 'origin' in SIG.mismatch(GridSignature('map', (0.0, 0.0, 0.0), SIG.shape, 0.1))
    assert 'shape' in SIG.mismatch(GridSignature('map', SIG.origin, (1, 2, 3), 0.1))
    assert SIG.mismatch(GridSignature.of(GRID, 'map')) == ''


def test_bad_bytes_are_refused_with_a_reason():
    data = encode(_message())
    with pytest.raises(TeamPacketError, match='magic'):
        decode(b'XXXX' + data[4:])
    with pytest.raises(TeamPacketError, match='version'):
        decode(data[:4] + bytes([9]) + data[5:])
    with pytest.raises(TeamPacketError, match='truncated'):
        decode(data[:-10])
    with pytest.raises(TeamPacketError, match='after the last entry'):
        decode(data + b'\0')
    with pytest.raises(TeamPacketError, match='truncated'):
        decode(b'')


def _forged(payload, bits=8, scale=0.5):
    """A one-entry increment for ``SIG`` with ``payload`` as its bytes (the layout of the module)."""
    frame = b'map'
    return b''.join([struct.pack('<4sBBH', b'DYTE', 1, INCREMENT, 1), bytes([len(frame)]), frame,
                     struct.pack('<3d3Id', *SIG.origin, *SIG.shape, SIG.resolution), bytes([1]), b'a',
                     struct.pack('<QQQddBdI', 1, 0, 1, 0.0, 1.0, bits, scale, len(payload)), payload,
                     struct.pack('<H', 0)])


def test_a_hand_built_message_reads_back():
    q = np.arange(SIG.n_cells, dtype=np.int64) % 100 - 50
    out = decode(_forged(zlib.compress(q.astype('<i1').tobytes())))
    np.testing.assert_array_equal(out.entries[0].values, q * 0.5)


def test_a_payload_of_the_wrong_size_is_refused_without_inflating_it_all():
    with pytest.raises(TeamPacketError, match='payload holds'):
        decode(_forged(zlib.compress(bytes(SIG.n_cells * 1000))))
    with pytest.raises(TeamPacketError, match='payload holds'):
        decode(_forged(zlib.compress(bytes(SIG.n_cells - 1))))
    with pytest.raises(TeamPacketError, match='does not decompress'):
        decode(_forged(b'not zlib'))
    with pytest.raises(TeamPacketError, match='bit'):
        decode(_forged(zlib.compress(bytes(SIG.n_cells)), bits=4))
    with pytest.raises(TeamPacketError, match='scale'):
        decode(_forged(zlib.compress(bytes(SIG.n_cells)), scale=float('nan')))


def test_encode_refuses_values_that_do_not_fit():
    with pytest.raises(ValueError):
        encode(TeamMessage(INCREMENT, SIG, [TeamEntry('a', 1, 0, 1, 0.0, 1.0, np.zeros(3))]))
    with pytest.raises(ValueError):
        quantize(np.array([np.nan]), 8)
    with pytest.raises(ValueError):
        encode(TeamMessage(INCREMENT, SIG, []))
