# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The simulated sensors' timeline: phases, periods, exact packet boundaries, order of simultaneous events."""

import pytest

from dynarray_ros.simulation.sensor_schedule import (AUDIO_PACKET, GROUND_TRUTH, IMAGE, ODOMETRY,
                                                     PACKET_MIDPOINT, SensorSchedule)


def _play(schedule, until):
    events = []
    while schedule.next_time() <= until:
        t = schedule.next_time()
        events += [(t, e.kind, e.index) for e in schedule.take_due(t)]
    return events


def test_first_events_and_their_order_at_equal_times():
    s = SensorSchedule(packet_s=0.2, odometry_period_s=0.1, image_period_s=0.4, ground_truth_period_s=1.0)
    events = _play(s, 0.4 + 1e-12)
    # t = 0: odometry before ground truth; t = 0.2: the first image before the midpoint... and so on
    assert [(round(t, 9), k) for t, k, _ in events] == [
        (0.0, ODOMETRY), (0.0, GROUND_TRUTH), (0.1, ODOMETRY), (0.1, PACKET_MIDPOINT),
        (0.2, ODOMETRY), (0.2, IMAGE), (0.2, AUDIO_PACKET), (0.3, ODOMETRY), (0.3, PACKET_MIDPOINT),
        (0.4, ODOMETRY), (0.4, AUDIO_PACKET)]


def test_packets_are_due_when_complete_at_exact_multiples():
    packet_s = 2048 / 11025
    s = SensorSchedule(packet_s, 1 / 30.0, 1 / 3.0, 1.0)
    packets = [(t, i) for t, k, i in _play(s, 60.0) if k == AUDIO_PACKET]
    assert [i for _, i in packets] == list(range(len(packets)))
    for t, i in packets:
        assert t == (i + 1) * packet_s  # from the count, not a running sum
    mids = [t for t, k, _ in _play(SensorSchedule(packet_s, 1.0, 1.0, 1.0), 10.0) if k == PACKET_MIDPOINT]
    assert mids[0] == pytest.approx(0.5 * packet_s) and mids[5] == pytest.approx(5.5 * packet_s)


def test_nearly_equal_times_are_simultaneous():
    s = SensorSchedule(packet_s=1.0, odometry_period_s=0.1, image_period_s=10.0, ground_truth_period_s=10.0)
    for _ in range(10):  # ten additions of 0.1 do not make exactly 1.0
        s.take_due(s.next_time())
    kinds = [e.kind for e in s.take_due(s.next_time())]
    assert kinds == [ODOMETRY, AUDIO_PACKET]
