# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.packet_queue: packets leave once odometry and images cover them, or the waits run out."""

import threading
import time

import numpy as np

from dynarray_ros.acoustics.image_progress import ImageProgress
from dynarray_ros.acoustics.packet_queue import PacketQueue, QueuedPacket


def _packet(stamp, arrival=None):
    return QueuedPacket(stamp, np.zeros((2, 4)), ['a', 'b'], time.monotonic() if arrival is None else arrival)


def _next(q, odom_wait=0.0, needs_odometry=True, images=False, mic_wait=0.0, missed=None):
    with q.cv:
        return q.next(lambda: True, odom_wait, needs_odometry, lambda: images, mic_wait,
                      missed if missed is not None else (lambda notes: None))


def test_put_drops_the_oldest_beyond_max_len():
    q = PacketQueue(threading.Condition(), ImageProgress())
    with q.cv:
        assert not q.put(_packet(1.0), 2) and not q.put(_packet(2.0), 2)
        assert q.put(_packet(3.0), 2) and len(q) == 2
    assert _next(q)[0].stamp == 2.0


def test_waits_for_odometry_then_for_the_images():
    q = PacketQueue(threading.Condition(), ImageProgress())
    with q.cv:
        q.put(_packet(1.0), 10)
        q.covered_by_odometry(1.5)
    packet, ahead = _next(q, odom_wait=60.0)       # covered: no wait
    assert packet.stamp == 1.0 and not ahead
    with q.cv:
        q.put(_packet(2.0), 10)
    start = time.monotonic()
    packet, ahead = _next(q, odom_wait=0.2)         # not covered: waits odom_wait, then goes
    assert packet.stamp == 2.0 and time.monotonic() - start >= 0.15
    with q.cv:
        q.put(_packet(3.0), 10)
        q.progress.on_progress(3.0, 3_000_000_000, False, time.monotonic(), 5.0)
    packet, ahead = _next(q, needs_odometry=False, images=True, mic_wait=5.0)  # images done up to 3.0
    assert packet.stamp == 3.0 and not ahead


def test_a_stalled_image_stream_does_not_hold_packets():
    q = PacketQueue(threading.Condition(), ImageProgress())
    notes = []
    with q.cv:
        q.put(_packet(5.0, arrival=time.monotonic() - 10.0), 10)
        q.progress.on_progress(4.0, 4_000_000_000, True, time.monotonic() - 10.0, 2.0)  # promise never kept
    packet, ahead = _next(q, needs_odometry=False, images=True, mic_wait=2.0, missed=notes.extend)
    assert packet.stamp == 5.0 and ahead and [n.stamp for n in notes] == [4.0]
    with q.cv:
        assert q.next(lambda: False, 0.0, False, lambda: False, 0.0, notes.extend) == (None, False)


def _big(stamp, nbytes):
    return QueuedPacket(stamp, np.zeros((1, nbytes // 8)), ['a'], time.monotonic())


def test_put_drops_the_oldest_beyond_the_byte_budget_and_counts_bytes():
    q = PacketQueue(threading.Condition(), ImageProgress())
    with q.cv:
        assert q.put(_big(1.0, 4000), 100, max_bytes=10000) == 0
        assert q.put(_big(2.0, 4000), 100, max_bytes=10000) == 0
        assert q.put(_big(3.0, 4000), 100, max_bytes=10000) == 1 and q.nbytes == 8000
    assert _next(q)[0].stamp == 2.0 and q.nbytes == 4000
    assert _next(q)[0].stamp == 3.0 and q.nbytes == 0


def test_refused_odometry_covers_nothing_and_a_re_anchor_moves_the_coverage_back():
    q = PacketQueue(threading.Condition(), ImageProgress())
    with q.cv:
        q.on_odometry('ok', 50.0, (40.0, 50.0))
        q.on_odometry('time_jump', 1e9, (40.0, 50.0))
        assert q.odometry_until == 50.0
        q.on_odometry('reanchored', 3.0, (2.9, 3.0))
        assert q.odometry_until == 3.0


def test_a_packet_stops_waiting_for_an_image_stream_that_cannot_catch_up():
    progress = ImageProgress()
    q = PacketQueue(threading.Condition(), progress)
    timeouts = []
    with q.cv:
        progress.on_progress(1.0, 1_000_000_000, False, now=time.monotonic(), mic_wait=60.0)
        q.put(_packet(5.0), 10)
        q.put(_packet(5.2), 10)
        start = time.monotonic()
        packet, ahead = q.next(lambda: True, 0.0, False, lambda: True, 60.0, lambda notes: None,
                               progress_timeout=0.3, timed_out=timeouts.append)
        assert packet.stamp == 5.0 and ahead and 0.25 <= time.monotonic() - start < 5.0
        assert len(timeouts) == 1 and 'did not reach the packet stamp' in timeouts[0]
        start = time.monotonic()
        packet, ahead = q.next(lambda: True, 0.0, False, lambda: True, 60.0, lambda notes: None,
                               progress_timeout=0.3, timed_out=timeouts.append)
        assert packet.stamp == 5.2 and time.monotonic() - start < 0.2 and len(timeouts) == 1
