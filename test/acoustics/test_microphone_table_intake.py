# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.microphone_table_intake: table rows into the wireless store, snapshot losses, markers ignored."""

from collections import Counter
from types import SimpleNamespace

import numpy as np

from dynarray_ros.acoustics.microphone_table_intake import MicrophoneTableIntake
from dynarray_ros.acoustics.wireless_microphones import WirelessMicrophoneStore

COV = np.array([[4e-4, 1e-4, 0.0], [1e-4, 1e-4, 0.0], [0.0, 0.0, 9e-6]])


def _row(channel, position, covariance=COV, age=0.0):
    return SimpleNamespace(channel=channel, position=np.array(position, dtype=float),
                           covariance=np.asarray(covariance, dtype=float), age=age)


def _intake():
    store = WirelessMicrophoneStore(channel_of={'wireless_a': 2, 'wireless_b': 3}, world_frame='odom')
    counts, warnings = Counter(), []

    def sighting(*args):
        key, problem = store.take(*args)
        if problem:
            warnings.append(problem)
        elif key:
            counts[key] += 1
    return store, MicrophoneTableIntake(sighting, lambda key: counts.update([key])), counts, warnings


def test_rows_become_sightings_named_by_channel_at_their_last_sighting():
    store, intake, counts, warnings = _intake()
    assert not intake.markers_ignored()
    intake.take(10.0, 'odom', [_row(2, [1.0, 0.5, 0.8]), _row(3, [-1.0, 1.0, 0.4], COV / 4, age=0.5)])
    known = store.at(10.0, 2.0)
    assert sorted(known) == ['wireless_a', 'wireless_b'] and not warnings
    np.testing.assert_array_equal(known['wireless_a'].covariance, COV)
    assert known['wireless_a'].sigma == np.sqrt(np.linalg.eigvalsh(COV)[-1])
    assert 'wireless_b' in store.at(9.6, 2.0) and 'wireless_b' not in store.at(9.4, 2.0)  # seen at 9.5 s
    assert counts['microphone tables'] == 1 and counts['microphone observations'] == 2
    assert intake.markers_ignored() and intake.markers_ignored()
    assert counts['microphones markers ignored'] == 2


def test_a_microphone_missing_from_the_next_table_is_lost():
    store, intake, counts, _ = _intake()
    intake.take(10.0, 'odom', [_row(2, [1.0, 0.5, 0.8]), _row(3, [-1.0, 1.0, 0.4])])
    intake.take(10.1, 'odom', [_row(2, [1.0, 0.5, 0.8])])
    assert sorted(store.at(10.05, 2.0)) == ['wireless_a', 'wireless_b']
    assert sorted(store.at(10.2, 2.0)) == ['wireless_a']
    assert counts['microphones lost'] == 1


def test_bad_rows_are_refused_with_a_warning_and_the_good_ones_used():
    store, intake, counts, warnings = _intake()
    not_psd = np.diag([1e-4, -1e-3, 1e-4])
    intake.take(10.0, 'odom', [_row(2, [np.nan, 0.5, 0.8]), _row(3, [-1.0, 1.0, 0.4], not_psd),
                               _row(3, [-1.0, 1.0, 0.4], age=-1.0), _row(7, [0, 0, 0]),
                               _row(2, [1.0, 0.5, 0.8])])
    assert sorted(store.at(10.0, 2.0)) == ['wireless_a']
    assert len(warnings) == 4     # two BAD wireless_b, one BAD wireless_a, channel 7 unknown
    intake.take(10.1, 'other_frame', [_row(3, [-1.0, 1.0, 0.4])])
    assert 'wireless_b' not in store.at(10.1, 2.0) and 'frame' in warnings[-1]


def test_rows_are_named_by_channel_so_channel_0_is_a_microphone_and_robot_channels_are_refused():
    store = WirelessMicrophoneStore(channel_of={'robot_left': 1, 'wireless_z': 0}, world_frame='odom',
                                    robot=['robot_left'])
    counts, warnings = Counter(), []

    def sighting(*args):
        key, problem = store.take(*args)
        counts[key] += 1
        if problem:
            warnings.append(problem)
    intake = MicrophoneTableIntake(sighting, lambda key: counts.update([key]),
                                   {1: 'robot_left', 0: 'wireless_z'})
    intake.take(5.0, 'odom', [_row(0, [1.0, 0.5, 0.8]), _row(1, [4.0, -3.0, 0.2])])
    assert sorted(store.at(5.0, 2.0)) == ['wireless_z']
    assert counts['robot microphone markers'] == 1 and counts['unnamed microphone markers'] == 0
    assert counts['microphone observations'] == 1 and len(warnings) == 1
