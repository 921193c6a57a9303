# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node's packet queue: packets wait here until the inputs of their stamp are there.

A packet leaves the queue, oldest first, once odometry covers its stamp (or ``odom_wait`` wall seconds
after its arrival) and, while an image stream reports its progress, once the images up to its stamp are
done or that stream stopped advancing (``acoustics.image_progress``, ``mic_wait``). Beyond
``max_len`` packets the oldest is dropped. Thread-safe through the condition the node shares with its
other callbacks; times: stamps in s, wall times in monotonic s.
"""

from collections import deque
from dataclasses import dataclass
import math
import threading
import time
from typing import Any, Callable, List, Optional, Tuple

import numpy as np

from dynarray_ros.acoustics.image_progress import ImageProgress

#: wall seconds between two checks while a packet waits (bounds the reaction to a stop or a timeout)
POLL_S = 0.05
#: wall seconds an empty queue waits before it checks whether the node is stopping
IDLE_POLL_S = 0.2


@dataclass(frozen=True)
class QueuedPacket:
    """One packet's usable channels: ``frames`` (n, n_samples), ``names``, ``stamp`` s, wall ``arrival``."""

    stamp: float
    frames: np.ndarray
    names: List[str]
    arrival: float
    header_stamp: Any = None   # the stamp as received, put on the results exactly


class PacketQueue:
    """
    Packets waiting for odometry and images (module docstring).

    Parameters
    ----------
    cv : threading.Condition
        Held around every call here; notified by whoever brings new inputs (packets, odometry, images).
    progress : ImageProgress
        The image stream's progress (updated by the node under ``cv``).

    """

    def __init__(self, cv: threading.Condition, progress: ImageProgress):
        self.cv = cv
        self.progress = progress
        self.odometry_until = -math.inf   # newest accepted odometry stamp, s
        self._items = deque()

    def __len__(self):
        return len(self._items)

    def put(self, packet: QueuedPacket, max_len: int) -> bool:
        """Queue a packet (under ``cv``); return True when the oldest was dropped to make room."""
        dropped = len(self._items) >= max_len
        if dropped:
            self._items.popleft()
        self._items.append(packet)
        self.cv.notify_all()
        return dropped

    def covered_by_odometry(self, stamp: float):
        """Odometry up to ``stamp`` s has arrived (under ``cv``)."""
        self.odometry_until = max(self.odometry_until, stamp)
        self.cv.notify_all()

    def next(self, running: Callable[[], bool], odom_wait: float, needs_odometry: bool,
             images: Callable[[], bool],
             mic_wait: float, missed: Callable[[list], None]) -> Tuple[Optional[QueuedPacket], bool]:
        """
        Block (under ``cv``) until the oldest packet may go: ``(packet, ahead of the images)``.

        ``needs_odometry``: wait up to ``odom_wait`` s for odometry covering it; then, when ``images()``
        (an image stream reports its progress), wait for it (``mic_wait``). ``ahead``: the packet goes
        before the images of its stamp are done. ``missed(notes)`` gets the promises that timed out
        meanwhile. The packet is None once ``running()`` is False.
        """
        while running() and not self._items:
            self.cv.wait(IDLE_POLL_S)
        if not running():
            return None, False
        head = self._items[0]
        deadline = head.arrival + odom_wait
        while (running() and needs_odometry and self.odometry_until < head.stamp
               and time.monotonic() < deadline):
            self.cv.wait(min(POLL_S, max(1e-3, deadline - time.monotonic())))
        ahead = False
        if images():
            while running():
                now = time.monotonic()
                missed(self.progress.apply(now, mic_wait))  # a held promise may have timed out
                if self.progress.covers(head.stamp) or not self.progress.alive(now, head.arrival, mic_wait):
                    break
                self.cv.wait(POLL_S)
            ahead = not self.progress.covers(head.stamp)
        return (self._items.popleft() if running() else None), ahead
