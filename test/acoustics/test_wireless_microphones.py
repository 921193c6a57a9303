# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.wireless_microphones: sightings looked up by packet stamp."""

import numpy as np

from dynarray_ros.acoustics.wireless_microphones import LOCATED, WirelessMicrophoneStore


def test_latest_sighting_at_or_before_the_stamp_within_the_timeout():
    s = WirelessMicrophoneStore(history=8)
    s.add('a', 2, 10.0, [1, 0, 0], 0.01)
    s.add('a', 2, 11.0, [2, 0, 0], 0.02)
    s.add('b', 3, 10.5, [0, 1, 0], 0.03)
    at = s.at(10.7, timeout=2.0)
    assert sorted(at) == ['a', 'b']
    np.testing.assert_array_equal(at['a'].position, [1, 0, 0])
    assert (at['a'].channel, at['a'].sigma) == (2, 0.01)
    assert s.at(11.0, 2.0)['a'].sigma == 0.02
    assert 'a' not in s.at(9.9, 2.0)           # nothing before the stamp
    assert 'b' not in s.at(13.0, 2.0)          # seen 2.5 s before: too old
    assert s.names() == ['a', 'b']


def test_lost_hides_earlier_sightings_and_order_is_kept():
    s = WirelessMicrophoneStore(history=3)
    s.remove('never', 1.0)                     # a microphone never seen is not recorded
    s.add('a', 2, 10.0, [1, 0, 0], 0.01)
    s.remove('a', 11.0)
    assert 'a' in s.at(10.5, 5.0) and 'a' not in s.at(11.5, 5.0)
    assert s.names() == []
    s.add('a', 2, 10.8, [3, 0, 0], 0.01)       # out of order: sorted in before the loss
    np.testing.assert_array_equal(s.at(10.9, 5.0)['a'].position, [3, 0, 0])
    assert 'a' not in s.at(11.5, 5.0)
    s.add('a', 2, 9.0, [9, 0, 0], 0.01)        # history 3: the oldest entry is forgotten
    assert 'a' not in s.at(10.5, 5.0) or s.at(10.5, 5.0)['a'].position[0] != 9
    s.clear()
    assert s.at(20.0, 100.0) == {} and s.names() == []


def test_take_checks_entries_against_the_array_file():
    from dynarray_ros.acoustics.wireless_microphones import BAD, CLEAR, LOCATED, LOST
    s = WirelessMicrophoneStore(channel_of={'wa': 2, 'wb': 3}, world_frame='odom')
    assert s.take(LOCATED, 'wa', 2, 1.0, 'odom', [1, 2, 3], 0.01) == ('microphone observations', None)
    assert s.take(LOCATED, '', 3, 1.0, '', [0, 0, 1], 0.02)[0] == 'microphone observations'  # by channel
    assert s.names() == ['wa', 'wb']
    key, why = s.take(LOCATED, 'stranger', 9, 1.0, 'odom', [0, 0, 0], 0.0)
    assert key == 'unknown microphones' and 'not a microphone of the array file' in why
    key, why = s.take(LOCATED, 'wa', 2, 2.0, 'map', [0, 0, 0], 0.0)
    assert key == 'microphones in wrong frame' and "'map'" in why
    assert s.take(BAD, 'wa', 2, 2.0, 'odom')[0] == 'bad microphone markers'
    assert s.take(LOST, '', 2, 3.0) == ('microphones lost', None)
    assert s.names() == ['wb'] and s.take(LOST, '', 7, 3.0) == ('', None)
    assert s.take(CLEAR, '', 0, 4.0) == ('', None) and s.names() == []


def test_a_full_covariance_is_stored_and_returned():
    store = WirelessMicrophoneStore(channel_of={'wireless_a': 2}, world_frame='odom')
    cov = np.array([[4e-4, 1e-4, 0.0], [1e-4, 1e-4, 0.0], [0.0, 0.0, 9e-6]])
    assert store.take(LOCATED, '', 2, 1.0, 'odom', [1.0, 2.0, 0.5], 0.02, cov)[1] is None
    store.add('wireless_a', 2, 2.0, [1.0, 2.0, 0.6], 0.01)   # no covariance: sigma^2 I
    first, second = store.at(1.5, 5.0)['wireless_a'], store.at(2.5, 5.0)['wireless_a']
    np.testing.assert_array_equal(first.covariance, cov)
    np.testing.assert_array_equal(first.position_covariance(), cov)
    assert second.covariance is None
    np.testing.assert_allclose(second.position_covariance(), np.eye(3) * 1e-4)


def test_robot_microphones_and_unset_markers_are_refused():
    from dynarray_ros.acoustics.wireless_microphones import LOCATED, LOST
    s = WirelessMicrophoneStore(channel_of={'rl': 0, 'rr': 1, 'wa': 2}, world_frame='odom',
                                robot=['rl', 'rr'])
    key, why = s.take(LOCATED, 'rr', 1, 1.0, 'odom', [5, 5, 5], 0.01)
    assert key == 'robot microphone markers' and 'robot-mounted microphone rr' in why
    key, why = s.take(LOCATED, '', 1, 1.0, 'odom', [5, 5, 5], 0.01)   # by channel: the same refusal
    assert key == 'robot microphone markers'
    key, why = s.take(LOCATED, '', 0, 1.0, 'odom', [5, 5, 5], 0.01)   # an unset marker
    assert key == 'unnamed microphone markers' and 'id 0 and empty text' in why
    assert s.take(LOST, 'rl', 0, 2.0)[0] == 'robot microphone markers'
    assert s.names() == [] and s.at(1.0, 10.0) == {}
    assert s.take(LOCATED, 'wa', 2, 1.0, 'odom', [1, 2, 3], 0.01)[0] == 'microphone observations'


def test_a_fusion_never_lets_a_marker_move_a_robot_microphone():
    from pathlib import Path
    from dynarray_ros.acoustics.packet_fusion import PacketFusion
    from dynarray_ros.acoustics.source_localization import SourceLocalizer
    from dynarray_ros.core.array_config import load_array_config
    from dynarray_ros.core.diagnostics import Diagnostics
    from dynarray_ros.core.geometry import PoseBuffer, Transform
    import threading
    cfg = load_array_config(Path(__file__).resolve().parents[2] / 'config' / 'array.yaml')
    poses = PoseBuffer()
    poses.add(1.0, Transform.identity())
    warnings = []
    fusion = PacketFusion(SourceLocalizer.from_config(cfg), cfg, poses, threading.Lock(), Diagnostics('t'),
                          lambda *a: None, lambda *w: warnings.append(w))
    robot = next(m for m in cfg.microphones if m.mount == 'robot')
    fusion.sighting('located', robot.name, robot.channel, 1.0, cfg.world_frame, np.array([9.0, 9.0, 9.0]),
                    0.01)
    assert warnings[-1][0] == 'robot microphone markers'
    known = fusion.known(1.0, poses.at(1.0), 0.005, 2.0)
    assert np.allclose(known[robot.name].position, robot.position)
