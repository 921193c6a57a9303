# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The callback-side block queue: copies, sample indices per stream, generations, drops when full."""

from types import SimpleNamespace

import numpy as np

from dynarray_ros.audio.block_queue import BlockQueue


def _callback(q, data, adc=1.5, now=1.6, overflow=False):
    q.callback(data, len(data), SimpleNamespace(inputBufferAdcTime=adc, currentTime=now),
               SimpleNamespace(input_overflow=overflow))


def test_blocks_are_copied_and_indexed_from_the_stream_start():
    q = BlockQueue(8)
    assert q.start_stream() == 1
    buf = np.ones((4, 2), dtype=np.float32)
    _callback(q, buf)
    buf[:] = 7.0  # PortAudio re-uses its buffer: the queued block must not change
    _callback(q, buf, overflow=True)
    a, b = q.get(0.1), q.get(0.1)
    assert (a.index, a.frames, b.index) == (0, 4, 4)
    assert np.all(a.samples == 1.0) and np.all(b.samples == 7.0)
    assert a.generation == b.generation == 1 and not a.overflow and b.overflow
    assert (a.adc_time, a.callback_time) == (1.5, 1.6) and a.arrival_ns > 0
    assert q.get(0.01) is None


def test_a_new_stream_restarts_indices_and_a_full_queue_counts_drops():
    q = BlockQueue(2)
    q.start_stream()
    for _ in range(3):
        _callback(q, np.zeros((4, 1), dtype=np.float32))
    assert q.full_events == 1 and q.depth() == 2
    assert q.start_stream() == 2
    q.get(0.1), q.get(0.1)
    _callback(q, np.zeros((4, 1), dtype=np.float32))
    block = q.get(0.1)
    assert block.generation == 2 and block.index == 0
