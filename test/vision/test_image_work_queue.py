# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""vision.image_work_queue: named work items in stamp order, stale images skipped, expiries kept in place."""

from dynarray_ros.vision.image_work_queue import ExpireTracks, ImageWork, ImageWorkQueue, SkippedImage


def _stamps(q):
    out = []
    while len(q):
        it = q.pop()
        out.append((type(it).__name__, it.stamp))
    return out


def test_items_are_kept_in_stamp_order_but_never_before_an_expiry():
    q = ImageWorkQueue()
    q.add(ImageWork(2.0, 'img2', 'cam', 0.0))
    q.add(SkippedImage(1.0, 0.0))
    q.add(ExpireTracks(5.0, 0.0))
    q.add(ImageWork(1.5, 'img15', 'cam', 0.0))   # after the expiry: not sorted in front of it
    assert isinstance(q.head(), SkippedImage) and len(q) == 4
    assert _stamps(q) == [('SkippedImage', 1.0), ('ImageWork', 2.0), ('ExpireTracks', 5.0),
                          ('ImageWork', 1.5)]


def test_stale_images_become_skipped_except_the_newest():
    q = ImageWorkQueue()
    for i, arrival in enumerate((0.0, 0.1, 0.2, 5.0)):
        q.add(ImageWork(float(i), f'img{i}', 'cam', arrival, header_stamp=f'h{i}'))
    assert q.skip_stale(now=1.0, max_lag=0.0) == 0                  # 0: never
    assert q.skip_stale(now=1.0, max_lag=0.85) == 2                 # 0.9 and 1.0 s waited; 0.8 s did not
    items = [q.pop() for _ in range(4)]
    assert [type(i).__name__ for i in items] == ['SkippedImage', 'SkippedImage', 'ImageWork', 'ImageWork']
    assert items[0].header_stamp == 'h0'                             # the progress keeps the exact stamp
    q.add(ImageWork(9.0, 'only', 'cam', 0.0))
    assert q.skip_stale(now=100.0, max_lag=1.0) == 0                 # the newest image is always processed
    q.drop_oldest()
    assert len(q) == 0


def test_next_waits_for_odometry_only_for_images():
    import threading
    import time
    cv = threading.Condition()
    q = ImageWorkQueue()
    now = time.monotonic()
    q.add(SkippedImage(1.0, now))
    q.add(ImageWork(2.0, 'img', 'cam', now))
    with cv:
        item, stale = q.next(cv, lambda: True, odom_wait=60.0, max_lag=0.0)
        assert isinstance(item, SkippedImage) and stale == 0          # no odometry needed for a skip
        q.odometry_until = 2.0
        item, _ = q.next(cv, lambda: True, odom_wait=60.0, max_lag=0.0)
        assert isinstance(item, ImageWork) and item.stamp == 2.0      # covered: no wait
        q.add(ImageWork(3.0, 'img', 'cam', time.monotonic()))
        start = time.monotonic()
        item, _ = q.next(cv, lambda: True, odom_wait=0.2, max_lag=0.0)
        assert item.stamp == 3.0 and time.monotonic() - start >= 0.15  # waited odom_wait, then went
        assert q.next(cv, lambda: False, 0.0, 0.0) == (None, 0)


def test_a_quiet_camera_queues_one_expiry_at_a_time():
    q = ImageWorkQueue()
    assert not q.covered_by_odometry(10.0, True, 2.0, 0.0)          # no image yet: nothing to expire
    assert q.odometry_until == 10.0
    q.image_received(10.0)
    assert not q.covered_by_odometry(12.0, True, 2.0, 0.0)          # 2 s: not more than the timeout
    assert not q.covered_by_odometry(13.0, False, 2.0, 0.0)         # no tracks: nothing to expire
    assert q.covered_by_odometry(12.5, True, 2.0, 7.0)
    assert not q.covered_by_odometry(14.0, True, 2.0, 8.0)          # one queued already
    assert q.odometry_until == 14.0 and len(q) == 1
    item = q.pop()
    assert isinstance(item, ExpireTracks) and (item.stamp, item.arrival) == (12.5, 7.0)
    assert q.covered_by_odometry(15.0, True, 2.0, 9.0)              # taken: the next may be queued
    with _NoWait() as cv:
        item, stale = q.next(cv, lambda: True, 0.0, 0.0)
    assert isinstance(item, ExpireTracks) and stale == 0
    assert q.covered_by_odometry(16.0, True, 2.0, 9.5)              # taken through next() as well


class _NoWait:
    """A condition for `next` that never needs to wait (an item is always there)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def wait(self, timeout):
        raise AssertionError('next() waited although an item was queued')


class _Decoded:
    def __init__(self, nbytes):
        import numpy as np
        self.gray = np.zeros(nbytes, dtype=np.uint8)
        self.mosaic = None


def test_the_queue_counts_bytes_and_makes_room_by_count_and_bytes():
    q = ImageWorkQueue()
    for k in range(3):
        q.add(ImageWork(float(k), _Decoded(1000), 'cam', 0.0))
    q.add(SkippedImage(5.0, 0.0))
    assert q.nbytes == 3000
    assert q.make_room(max_len=10, max_bytes=2500, nbytes=1000) == 2   # two oldest images leave
    assert q.nbytes == 1000 and len(q) == 2
    assert q.make_room(max_len=2, max_bytes=1e9, nbytes=10) == 1       # by count
    assert q.skip_stale(now=100.0, max_lag=0.5) == 0 and q.nbytes == 0
    assert q.pop().stamp == 5.0 and q.nbytes == 0


def test_refused_odometry_covers_nothing_and_a_re_anchor_moves_the_coverage_back():
    q = ImageWorkQueue()
    assert not q.on_odometry('ok', 50.0, (0.0, 50.0), False, 2.0, 0.0)
    assert q.odometry_until == 50.0
    q.on_odometry('time_jump', 1e9, (0.0, 50.0), False, 2.0, 0.0)
    assert q.odometry_until == 50.0
    q.on_odometry('reanchored', 3.0, (2.9, 3.0), False, 2.0, 0.0)    # a replay looped back
    assert q.odometry_until == 3.0
