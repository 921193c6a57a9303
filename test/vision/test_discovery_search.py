# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""A discovery search guarded by odometry: waiting, start delay, timeouts, names from channels, verdicts."""

from dynarray_ros.vision.discovery import DiscoveryController
from dynarray_ros.vision.discovery_search import DiscoverySearch, DONE, SEARCHING, WAITING_FOR_ODOMETRY


def _search(**kw):
    c = DiscoveryController(['wireless_a', 'wireless_b'], angular_speed=0.5, grace_s=0.0, **kw)
    return DiscoverySearch(c, {2: 'wireless_a', 3: 'wireless_b'}, start_s=10.0)


def test_turns_only_after_odometry_and_the_start_delay_then_finds_everything():
    s = _search()
    assert s.state == WAITING_FOR_ODOMETRY and s.step(10.5, 5.0, 1.0).angular is None
    s.odometry(0.0, 11.0)
    assert s.state == SEARCHING
    assert s.step(11.5, 5.0, 1.0).angular is None  # within the start delay
    assert s.step(12.1, 5.0, 1.0).angular == 0.5
    # a sighting without a name is named after the array file's microphone on its channel
    assert s.sighting([('', 2), ('stranger', 9)], 12.2) == ['wireless_a']
    assert s.sighting([('wireless_a', 2)], 12.3) == []
    s.sighting([('wireless_b', 3)], 12.4)
    s.odometry(0.3, 12.5)
    step = s.step(12.6, 5.0, 1.0)
    assert step.finished == 'all found' and not step.failed and s.state == DONE
    assert s.result['found'] == ['wireless_a', 'wireless_b'] and s.result['unexpected'] == ['stranger']
    assert s.failure is None and s.step(13.0, 5.0, 1.0) == type(step)()


def test_no_odometry_or_odometry_that_stops_fails_with_the_reason():
    s = _search()
    step = s.step(16.0, 5.0, 1.0)
    assert step.failed and step.finished == 'no odometry within 5 s'
    assert s.result['reason'] == s.failure == 'no odometry within 5 s'
    s = _search()
    s.odometry(0.0, 10.0)
    s.step(12.0, 5.0, 1.0)
    step = s.step(15.5, 5.0, 1.0)
    assert step.failed and s.result['reason'] == 'odometry stopped for more than 5 s'
