# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Stream inclusion: exactly the microphones with known positions, degenerate pairs reported."""

import numpy as np
import pytest

from dynarray_ros.acoustics.stream_inclusion import microphone_pairs, select_streams
from dynarray_ros.core.microphone import KnownMicrophone

NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']


def _known(*names):
    return {n: KnownMicrophone(n, NAMES.index(n), np.array([NAMES.index(n), 0.0, 1.0]), 0.01) for n in names}


def test_zero_one_two_known_microphones():
    assert select_streams(NAMES, {}) is None
    assert select_streams(NAMES, _known('wireless_a')) is None
    idx, ids, pos, sig = select_streams(NAMES, _known('wireless_b', 'robot_left'))
    np.testing.assert_array_equal(idx, [0, 3])                   # packet order
    assert ids == ['robot_left', 'wireless_b']
    np.testing.assert_allclose(pos, [[0.0, 0.0, 1.0], [3.0, 0.0, 1.0]])
    np.testing.assert_allclose(sig, [0.01, 0.01])


def test_exclusions_and_unknown_channels():
    known = _known(*NAMES)
    known['ghost'] = KnownMicrophone('ghost', 9, np.zeros(3), 0.0)   # not in the packet
    idx, ids, _, _ = select_streams(NAMES, known, exclude=['robot_right'])
    assert ids == ['robot_left', 'wireless_a', 'wireless_b']
    known['wireless_a'] = KnownMicrophone('wireless_a', 2, np.array([np.nan, 0.0, 0.0]), 0.01)
    assert select_streams(NAMES, known, exclude=['robot_right', 'wireless_b']) is None
    with pytest.raises(ValueError, match='not unique'):
        select_streams(['a', 'a'], {})


def test_known_microphone_validation():
    with pytest.raises(ValueError, match='shape'):
        KnownMicrophone('m', 0, np.zeros(2))
    with pytest.raises(ValueError, match='sigma'):
        KnownMicrophone('m', 0, np.zeros(3), -0.1)


def test_duplicate_positions_drop_the_pair_and_report_it():
    pos = np.array([[0.0, 0.0, 1.0], [0.0, 0.0002, 1.0], [0.5, 0.0, 1.0]])
    pairs, dropped = microphone_pairs(['a', 'b', 'c'], pos)
    np.testing.assert_array_equal(pairs, [[0, 2], [1, 2]])
    assert len(dropped) == 1 and dropped[0][:2] == ('a', 'b')
    assert dropped[0][2] == pytest.approx(0.0002)
    pairs, dropped = microphone_pairs(['a', 'b'], pos[:2])
    assert pairs.shape == (0, 2) and len(dropped) == 1
