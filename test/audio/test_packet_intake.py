# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""audio.packet_intake: stream checks, reports and the usable channels of each packet."""

import numpy as np

from dynarray_ros.audio.audio_packet import decode_packet, pack_packet
from dynarray_ros.audio.packet_intake import PacketIntake
from dynarray_ros.audio.stream_health import AudioStreamMonitor
from dynarray_ros.core.diagnostics import Diagnostics

FS, N = 16000.0, 1600
NAMES = ['a', 'b', 'c']


def _packet(frames, names, expected=NAMES):
    fields, data, step = pack_packet(frames, names)
    n = len(data) // step
    return decode_packet(fields, data, n, 1, step, step * n, False, expected_names=expected)


def _intake():
    warnings = []
    intake = PacketIntake(AudioStreamMonitor(FS, N), Diagnostics('test'), lambda *w: warnings.append(w))
    return intake, warnings


def test_good_packets_pass_with_their_usable_channels():
    intake, warnings = _intake()
    rng = np.random.default_rng(0)
    frames = 0.1 * rng.normal(size=(3, N))
    out = intake.accept(0.0, _packet(frames, NAMES))
    assert out[1] == NAMES and out[0].shape == (3, N) and warnings == []
    silent = frames.copy()
    silent[1] = 0.0  # a dead channel is left out and reported
    out = intake.accept(N / FS, _packet(silent, NAMES))
    assert out[1] == ['a', 'c'] and warnings[-1][0] == 'unusable channels'
    out = intake.accept(2 * N / FS, _packet(frames[:2], ['a', 'x']))
    assert out[1] == ['a'] and warnings[-1] == ('unknown channel names',
                                                'audio packet: fields not in the array file: x')
    assert intake.diag.counters['packets missing microphones'] == 1


def test_the_stream_check_refuses_and_refused_packets_keep_it_in_step():
    intake, warnings = _intake()
    frames = 0.1 * np.random.default_rng(1).normal(size=(3, N))
    assert intake.accept(0.0, _packet(frames, NAMES)) is not None
    assert intake.accept(0.0, _packet(frames, NAMES)) is None      # the same stamp again: refused
    assert warnings[-1][0] == 'duplicate stamps'
    intake.refused(N / FS, N, 'truncated')                          # undecodable, but its stamp counts
    assert warnings[-1] == ('bad audio packets', 'audio packet refused: truncated')
    assert intake.accept(2 * N / FS, _packet(frames, NAMES)) is not None
    assert 'audio gaps' not in intake.diag.counters


def test_received_packets_are_counted_and_ticked_before_decoding():
    intake, warnings = _intake()
    intake.received(100.0)
    intake.received(100.5)
    assert intake.diag.counters['audio packets received'] == 2 and warnings == []
    assert intake.diag.rate('audio packets', 101.0) > 0.0


def test_an_oversize_packet_is_refused_before_decoding_and_the_stream_kept_in_step():
    intake, warnings = _intake()
    assert not intake.oversize(0.0, N, 1000, limit=1000)
    assert intake.oversize(N / FS, N, 1001, limit=1000)
    assert warnings[-1][0] == 'bad audio packets' and 'max_packet_bytes (1000)' in warnings[-1][1]
    frames = 0.1 * np.random.default_rng(1).normal(size=(3, N))
    assert intake.accept(2 * N / FS, _packet(frames, NAMES)) is not None    # no false gap after it
    assert not any(w[0] == 'audio gaps' for w in warnings)


def test_a_far_future_packet_is_warned_as_stamps_ahead_and_not_counted_missed():
    intake, warnings = _intake()
    frames = 0.1 * np.random.default_rng(2).normal(size=(3, N))
    for k in range(3):
        intake.accept(k * N / FS, _packet(frames, NAMES))
    assert intake.accept(1e9, _packet(frames, NAMES)) is None
    assert warnings[-1][0] == 'stamps ahead' and intake.diag.get('packets missed (estimated)') == 0
    assert intake.accept(3 * N / FS, _packet(frames, NAMES)) is not None
