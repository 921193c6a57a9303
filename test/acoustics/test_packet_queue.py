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
