# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Audio packet byte layout: exact round trips, every malformed layout refused with its reason."""

import array

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from dynarray_ros.audio.audio_packet import (AudioPacketError, decode_packet, FieldSpec, FLOAT32, FLOAT64,
                                             INT16, pack_packet, unpack_packet)

NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']


def _signal(n_ch=4, n=2048, seed=0):
    rng = np.random.default_rng(seed)
    return (0.25 * rng.standard_normal((n_ch, n))).astype(np.float32)


def _packet(x=None, names=NAMES):
    x = _signal(len(names)) if x is None else x
    fields, data, step = pack_packet(x, names)
    return dict(fields=fields, data=data, width=x.shape[1], height=1, point_step=step,
                row_step=step * x.shape[1], is_bigendian=False)


def test_layout_is_the_topic_contract():
    x = _signal()
    fields, data, step = pack_packet(x, NAMES)
    assert step == 16 and [f.offset for f in fields] == [0, 4, 8, 12]
    assert all(f.datatype == FLOAT32 and f.count == 1 for f in fields)
    assert [f.name for f in fields] == NAMES
    # interleaved, little-endian: sample k of channel c sits at byte 16*k + 4*c
    raw = np.frombuffer(data, dtype='<f4')
    assert raw[4 * 100 + 2] == x[2, 100] and raw[4 * 2047 + 3] == x[3, 2047]
    assert len(data) == 16 * 2048


def test_round_trip_is_exact_from_bytes_and_array():
    x = _signal()
    p = _packet(x)
    frames, names = unpack_packet(**p)
    assert names == NAMES and frames.dtype == np.float32
    np.testing.assert_array_equal(frames, x)
    p['data'] = array.array('B', p['data'])  # what rclpy hands over
    np.testing.assert_array_equal(unpack_packet(**p)[0], x)


def test_big_endian_is_byte_swapped_and_accepted():
    x = _signal()
    p = _packet(x)
    p['data'] = np.ascontiguousarray(x.T, dtype='>f4').tobytes()
    p['is_bigendian'] = True
    d = decode_packet(**p)
    np.testing.assert_array_equal(d.frames, x)
    assert d.byte_swapped


def test_fields_in_any_offset_order_are_read():
    x = _signal(2, 50)
    rec = np.zeros(50, dtype={'names': ['b', 'a'], 'formats': ['<f4', '<f4'], 'offsets': [4, 0],
                              'itemsize': 8})
    rec['a'], rec['b'] = x[0], x[1]
    fields = [FieldSpec('b', 4), FieldSpec('a', 0)]
    frames, names = unpack_packet(fields, rec.tobytes(), 50, 1, 8, 8 * 50, False)
    assert names == ['b', 'a']
    np.testing.assert_array_equal(frames, x[[1, 0]])


def test_extra_fields_are_ignored_and_reported():
    names = NAMES + ['spare_7']
    x = _signal(5)
    d = decode_packet(**_packet(x, names), expected_names=NAMES)
    assert d.names == NAMES and d.ignored_fields == ['spare_7'] and d.missing_names == []
    np.testing.assert_array_equal(d.frames, x[:4])


def test_missing_microphones_are_reported():
    d = decode_packet(**_packet(_signal(2), NAMES[:2]), expected_names=NAMES)
    assert d.missing_names == ['wireless_a', 'wireless_b'] and d.usable.all()


def test_channel_flags_nan_dead_and_clipped():
    x = _signal()
    x[0, 17] = np.nan
    x[1] = 0.0                     # dead receiver
    x[2] = np.clip(8 * x[2], -1, 1)  # heavily clipped
    d = decode_packet(**_packet(x))
    assert d.nonfinite.tolist() == [True, False, False, False]
    assert d.constant.tolist() == [False, True, False, False]
    assert d.clipped.tolist() == [False, False, True, False]
    assert d.clipped_fraction[2] > 0.5 and d.clipped_fraction[3] == 0.0
    assert d.usable.tolist() == [False, False, False, True]
    text = ' | '.join(d.problems())
    assert 'NaN/Inf samples: robot_left' in text and 'constant (no signal): robot_right' in text
    assert 'clipped: wireless_a' in text
    x[3] = np.inf
    assert decode_packet(**_packet(x)).constant[3]  # no finite sample at all


def _mutate(case):
    p = _packet(_signal(4, 64))
    f = list(p['fields'])
    if case == 'duplicate_name':
        f[1] = FieldSpec('robot_left', 4)
    elif case == 'no_fields':
        f = []
    elif case == 'int16':
        f[2] = FieldSpec('wireless_a', 8, INT16)
    elif case == 'float64':
        f[0] = FieldSpec('robot_left', 0, FLOAT64)
    elif case == 'count2':
        f[3] = FieldSpec('wireless_b', 12, FLOAT32, 2)
    elif case == 'overlap':
        f[1] = FieldSpec('robot_right', 2)
    elif case == 'outside':
        f[3] = FieldSpec('wireless_b', 14)
    elif case == 'negative_offset':
        f[0] = FieldSpec('robot_left', -4)
    elif case == 'empty_name':
        f[0] = FieldSpec('', 0)
    elif case == 'width0':
        p.update(width=0, row_step=0, data=b'')
    elif case == 'huge':
        p.update(width=1 << 24, row_step=16 << 24)
    elif case == 'height2':
        p['height'] = 2
    elif case == 'height0':
        p['height'] = 0
    elif case == 'truncated':
        p['data'] = p['data'][:-3]
    elif case == 'too_long':
        p['data'] = p['data'] + b'\0' * 16
    elif case == 'row_step':
        p['row_step'] = 16 * 63
    elif case == 'point_step_small':
        p['point_step'] = 12
    elif case == 'field_count':
        f = f[:3]  # 3 fields in a 16-byte point
    elif case == 'point_step_zero':
        p['point_step'] = 0
    elif case == 'wrong_names':
        p['expected_names'] = ['m1', 'm2']
    elif case == 'width_not_int':
        p['width'] = 64.0
    elif case == 'data_not_bytes':
        p['data'] = 'abc'
    p['fields'] = f
    return p


ERRORS = {
    'duplicate_name': 'duplicate channel name(s): robot_left',
    'no_fields': 'packet has no fields',
    'int16': "field 'wireless_a' has datatype INT16, expected FLOAT32",
    'float64': "field 'robot_left' has datatype FLOAT64",
    'count2': "field 'wireless_b' has count 2",
    'overlap': "point_step inconsistent: field 'robot_left' at offset 0 overlaps field 'robot_right'",
    'outside': "point_step inconsistent: field 'wireless_b' at offset 14 does not fit in point_step 16",
    'negative_offset': "field 'robot_left' has negative offset -4",
    'empty_name': "channel name '' is not a non-empty string",
    'width0': 'width (number of samples) must be positive, got 0',
    'huge': 'width 16777216 samples exceeds the limit',
    'height2': 'height must be 1',
    'height0': 'height must be 1',
    'truncated': 'truncated data: 1021 bytes, expected row_step*height = 1024',
    'too_long': 'data has 1040 bytes, more than row_step*height = 1024',
    'row_step': 'row_step 1008 is smaller than width*point_step = 1024',
    'point_step_small': 'point_step inconsistent: 12 bytes per sample for 4 FLOAT32 fields',
    'field_count': 'point_step inconsistent: 16 bytes per sample for 3 FLOAT32 fields (expected 12; wrong',
    'point_step_zero': 'point_step must be positive',
    'wrong_names': 'no field is a microphone of the array',
    'width_not_int': 'width must be an integer',
    'data_not_bytes': 'data is not a byte buffer',
}


@pytest.mark.parametrize('case', sorted(ERRORS))
def test_malformed_packet_is_refused_with_its_reason(case):
    with pytest.raises(AudioPacketError) as err:
        decode_packet(**_mutate(case))
    assert ERRORS[case] in str(err.value)


def test_pack_refuses_bad_input():
    with pytest.raises(AudioPacketError, match='duplicate'):
        pack_packet(np.zeros((2, 4)), ['a', 'a'])
    with pytest.raises(AudioPacketError, match='2 channel names for 3 channels'):
        pack_packet(np.zeros((3, 4)), ['a', 'b'])
    with pytest.raises(AudioPacketError, match='shape'):
        pack_packet(np.zeros(4), ['a'])


_field = st.builds(FieldSpec, st.sampled_from(NAMES + ['x', '']), st.integers(-8, 40),
                   st.sampled_from([FLOAT32, FLOAT32, FLOAT64, INT16, 0, 99]), st.integers(0, 3))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fields=st.lists(_field, max_size=6), data=st.binary(max_size=600), width=st.integers(-2, 70),
       height=st.integers(-1, 3), point_step=st.integers(-4, 40), row_step=st.integers(-4, 1200),
       big=st.booleans(), expected=st.one_of(st.none(), st.just(NAMES)))
def test_fuzz_only_packet_errors_escape(fields, data, width, height, point_step, row_step, big, expected):
    try:
        d = decode_packet(fields, data, width, height, point_step, row_step, big, expected_names=expected)
    except AudioPacketError:
        return
    # whatever was accepted is self-consistent
    assert d.frames.shape == (len(d.names), width)
    assert len(data) == row_step * height and width * point_step <= row_step
