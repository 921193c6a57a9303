# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""channel_levels on synthetic blocks: a sine's known level, a dead channel, a clipped square."""

import numpy as np
import pytest

from dynarray_ros.audio.channel_levels import channel_levels, FLOOR_DBFS, format_levels

FS = 16000


def _block():
    t = np.arange(FS) / FS
    sine = 0.1 * np.sin(2 * np.pi * 440.0 * t)            # rms 0.1/sqrt2 = -23.0 dBFS, peak -20 dBFS
    square = np.sign(np.sin(2 * np.pi * 50.0 * t))         # full scale
    square[square == 0] = 1.0
    return np.stack([sine, np.zeros(FS), square, np.full(FS, 0.25)], axis=1).astype(np.float32)


def test_sine_level_zero_dead_square_clipped():
    levels = channel_levels(_block(), [('s', 0), ('z', 1), ('q', 2), ('dc', 3)])
    sine, zero, square, dc = levels
    assert sine.rms_dbfs == pytest.approx(20 * np.log10(0.1 / np.sqrt(2)), abs=0.01)
    assert sine.peak_dbfs == pytest.approx(-20.0, abs=0.01)
    assert sine.flag == 'ok' and sine.clipped_samples == 0
    assert zero.dead and zero.flag == 'DEAD' and zero.rms_dbfs == FLOOR_DBFS
    assert square.clipped and square.flag == 'CLIPPED' and square.clipped_samples == FS
    assert square.rms_dbfs == pytest.approx(0.0, abs=1e-6)
    assert dc.dead, 'a constant (stuck) channel is dead even when not zero'


def test_order_and_names_follow_the_microphones():
    levels = channel_levels(_block(), [('q', 2), ('s', 0)])
    assert [(lv.name, lv.channel) for lv in levels] == [('q', 2), ('s', 0)]
    table = format_levels(levels).splitlines()
    assert len(table) == 3 and table[1].split()[:2] == ['q', '2'] and table[1].endswith('CLIPPED')


def test_a_single_over_is_not_clipping():
    x = _block()[:, :1].copy()
    x[100, 0] = 1.0
    (level,) = channel_levels(x, [('s', 0)])
    assert level.clipped_samples == 1 and not level.clipped
