# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.extraction_schedule: at most one extraction per period, the newest evidence extracted at last."""

import pytest

from dynarray_ros.acoustics.extraction_schedule import ExtractionSchedule


def test_nothing_is_due_before_a_packet_was_used():
    s = ExtractionSchedule(0.2)
    assert not s.due(100.0) and s.wait_s(100.0) is None


def test_at_most_one_extraction_per_period_then_a_trailing_one():
    s = ExtractionSchedule(0.25)            # binary fractions: exact sums
    s.packet_used()
    assert s.due(10.0)                      # the first packet: at once
    s.extracted(10.0)
    assert not s.due(10.0625) and s.wait_s(10.0625) is None
    for now in (10.0625, 10.125, 10.1875):  # packets faster than the period: deferred
        s.packet_used()
        assert not s.due(now)
    assert s.wait_s(10.1875) == pytest.approx(0.0625)
    assert s.due(10.25)                     # the trailing extraction one period after the last start
    s.extracted(10.25)
    assert s.wait_s(10.3) is None


def test_period_zero_extracts_after_every_packet_and_a_reset_restarts():
    s = ExtractionSchedule(0.0)
    for now in (1.0, 1.0, 1.001):
        s.packet_used()
        assert s.due(now) and s.wait_s(now) == 0.0
        s.extracted(now)
    s = ExtractionSchedule(5.0)
    s.packet_used()
    s.extracted(1.0)
    s.reset()
    assert not s.due(1.1)
    s.packet_used()
    assert s.due(1.1)


def test_a_negative_period_is_refused():
    with pytest.raises(ValueError):
        ExtractionSchedule(-0.1)
