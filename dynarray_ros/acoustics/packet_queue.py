# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The fusion node's packet queue: packets wait here until the inputs of their stamp are there.

A packet leaves the queue, oldest first, once odometry covers its stamp (or ``odom_wait`` wall seconds
after its arrival) and, while an image stream reports its progress, once the images up to its stamp are
done or that stream stopped advancing (``acoustics.image_progress``, ``mic_wait``), at most
``progress_timeout`` wall seconds (then it goes, reported). Beyond ``max_len`` packets or ``max_bytes``
bytes of samples the oldest are dropped. Odometry that re-anchored on an earlier timeline (a replay
that looped) moves the odometry coverage back. Thread-safe through the condition the node shares with its
other callbacks; times: stamps in s, wall times in monotonic s.
"""

from collections import deque
from dataclasses import dataclass
import math
import threading
import time
from typing import Any, Callable, List, Optional, Tuple

import numpy as np

from dynarray_ros.acoustics.image_progress import ImageProgress, TIMEOUT, WAIT
from dynarray_ros.core.odometry_intake import REANCHORED, REFUSED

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

    @property
    def nbytes(self) -> int:
        """Bytes of samples the packet holds."""
        return int(self.frames.nbytes)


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
        self.nbytes = 0                   # bytes of samples queued
        self.waiting_for = ''             # what the head packet waits for ('' when none waits)
        self._items = deque()

    def __len__(self):
        return len(self._items)

    def put(self, packet: QueuedPacket, max_len: int, max_bytes: float = math.inf) -> int:
        """
        Queue a packet (under ``cv``); return how many of the oldest were dropped to make room.

        Room: at most ``max_len`` packets and ``max_bytes`` bytes of samples (a packet larger than the
        whole budget is the caller's to refuse before it gets here; it would empty the queue).
        """
        dropped = 0
        while self._items and (len(self._items) >= max_len or self.nbytes + packet.nbytes > max_bytes):
            self.nbytes -= self._items.popleft().nbytes
            dropped += 1
        self._items.append(packet)
        self.nbytes += packet.nbytes
        self.progress.note_audio(packet.stamp)
        self.cv.notify_all()
        return dropped

    def covered_by_odometry(self, stamp: float):
        """Odometry up to ``stamp`` s has arrived (under ``cv``)."""
        self.odometry_until = max(self.odometry_until, stamp)
        self.cv.notify_all()

    def on_odometry(self, outcome: str, stamp: float, span: Optional[Tuple[float, float]]):
        """
        Take a `core.odometry_intake` outcome of a pose at ``stamp`` s (under ``cv``).

        A refused pose covers nothing; one that re-anchored the buffer (``span``: its (oldest, newest)
        stamps) sets the coverage to the new timeline's newest stamp, even when that is earlier.
        """
        if outcome == REANCHORED and span is not None:
            self.odometry_until = span[1]
        elif outcome not in REFUSED:
            self.odometry_until = max(self.odometry_until, stamp)
        if self._items:  # only a queued packet waits for odometry: no wake-up of an idle worker
            self.cv.notify_all()

    def next(self, running: Callable[[], bool], odom_wait: float, needs_odometry: bool,
             images: Callable[[], bool], mic_wait: float, missed: Callable[[list], None],
             progress_timeout: float = math.inf,
             timed_out: Optional[Callable[[str], None]] = None) -> Tuple[Optional[QueuedPacket], bool]:
        """
        Block (under ``cv``) until the oldest packet may go: ``(packet, ahead of the images)``.

        ``needs_odometry``: wait up to ``odom_wait`` s for odometry covering it; then, when ``images()``
        (an image stream reports its progress), wait for it (``mic_wait``, at most ``progress_timeout`` s:
        then ``timed_out(message)``). ``ahead``: the packet goes before the images of its stamp are done.
        ``missed(notes)`` gets the promises that timed out meanwhile. The packet is None once
        ``running()`` is False.
        """
        while running() and not self._items:
            self.cv.wait(IDLE_POLL_S)
        if not running():
            return None, False
        head = self._items[0]
        deadline = head.arrival + odom_wait
        self.waiting_for = 'odometry' if needs_odometry else ''
        while (running() and needs_odometry and self.odometry_until < head.stamp
               and time.monotonic() < deadline):
            self.cv.wait(min(POLL_S, max(1e-3, deadline - time.monotonic())))
        ahead = False
        if images():
            self.waiting_for = 'image progress'
            since = time.monotonic()
            while running():
                now = time.monotonic()
                missed(self.progress.apply(now, mic_wait))  # a held promise may have timed out
                verdict = self.progress.gate(head.stamp, now, head.arrival, since, mic_wait, progress_timeout)
                if verdict == TIMEOUT and timed_out is not None:
                    timed_out(self.progress.timeout_message(head.stamp, progress_timeout))
                if verdict != WAIT:
                    break
                self.cv.wait(POLL_S)
            ahead = not self.progress.covers(head.stamp)
        self.waiting_for = ''
        if not running():
            return None, ahead
        item = self._items.popleft()  # the head, unless a put dropped it meanwhile
        self.nbytes -= item.nbytes
        return item, ahead
