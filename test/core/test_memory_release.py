# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.memory_release: freed memory is given back once a queue that held a burst has drained."""

import numpy as np

from dynarray_ros.core.memory_release import BurstRelease


def _rss_kib():
    with open('/proc/self/status') as f:
        return next(int(line.split()[1]) for line in f if line.startswith('VmRSS:'))


def test_a_release_is_due_only_after_a_burst_has_drained():
    r = BurstRelease(threshold=1000)
    assert r.update(500) is None and r.update(0) is None          # never above the threshold
    assert r.update(4000) is None and r.update(1500) is None      # above a quarter of the peak
    assert r.update(900) is not None and r.n_releases == 1         # drained: released once
    assert r.update(800) is None and r.update(0) is None           # no new burst since
    r.spike(5000)                                                  # a large message refused unheld
    assert r.update(0) is not None and r.n_releases == 2


def test_freed_small_blocks_are_given_back_to_the_system():
    r = BurstRelease(threshold=1)
    if not r.available:
        return  # not glibc: nothing to give back with
    # many small objects (below the mmap threshold) live on the heap; freeing them leaves the pages mapped
    blocks = [np.ones(1000) for _ in range(60000)]                 # about 480 MB of 8 kB blocks
    peak = _rss_kib()
    del blocks
    r.update(1 << 30)
    before = _rss_kib()
    assert r.update(0) is not None
    after = _rss_kib()
    assert before - after > 100_000, (peak, before, after)       # the release did it, not the free
