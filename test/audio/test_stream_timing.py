# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Node-clock times of captured blocks: offsets, their smoothing and steps, ADC versus arrival times."""

from itertools import count

import numpy as np

from dynarray_ros.audio.block_queue import CapturedBlock
from dynarray_ros.audio.stream_timing import (follow_offset, measure_offsets, OFFSET_STEP_NS, SOURCE_ADC,
                                              SOURCE_ARRIVAL, StreamTiming)

NS = 1_000_000_000


def _block(adc=0.0, current=0.0, arrival_ns=0):
    return CapturedBlock(1, np.zeros((4, 1), np.float32), 0, 4, adc, current, arrival_ns, False)


def test_offsets_come_from_the_quickest_reading():
    # monotonic reads: the second pair is 1 ns apart (the quickest), the others 100 ns
    mono = iter([0, 100, 1000, 1001, 2000, 2100])
    stream = iter([10.0, 20.0, 30.0])
    node = iter([10 * NS + 5, 20 * NS + 7, 30 * NS + 9])
    adc, m = measure_offsets(lambda: next(stream), lambda: next(node), lambda: next(mono))
    assert adc == 7 and m == 20 * NS + 7 - 1000


def test_follow_smooths_small_changes_and_takes_steps_at_once():
    assert follow_offset(1000, 2000) == 1100
    assert follow_offset(0, OFFSET_STEP_NS + 1) == OFFSET_STEP_NS + 1


def test_adc_times_are_used_when_reported_else_arrival_minus_latency():
    node = count(100 * NS, 0)  # the node clock stands still at 100 s
    timing = StreamTiming(lambda: 40.0, lambda: next(node), input_latency_s=0.05, monotonic_s=lambda: 0.0)
    assert timing.adc_offset_ns == 60 * NS
    t = timing.block_time(_block(adc=39.5, current=39.6), block_ns=NS // 10)
    assert t.source == SOURCE_ADC and t.observed_ns == 99_500_000_000 and t.latest_ns == 99_500_000_000
    arrival = 5 * NS
    t = timing.block_time(_block(arrival_ns=arrival), block_ns=NS // 10)
    assert t.source == SOURCE_ARRIVAL
    assert t.latest_ns == arrival + timing.mono_offset_ns - NS // 10
    assert t.observed_ns == t.latest_ns - 50_000_000


def test_offsets_are_remeasured_after_the_period():
    stream_time = [40.0]
    node = count(100 * NS, 0)
    timing = StreamTiming(lambda: stream_time[0], lambda: next(node), 0.0, monotonic_s=lambda: 0.0)
    stream_time[0] = 39.0  # the stream clock stepped back a second: the offset steps with it
    timing.refresh(0.5)
    assert timing.adc_offset_ns == 60 * NS
    timing.refresh(1.5)
    assert timing.adc_offset_ns == 61 * NS
