# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The mic_localizer's work queue: images to locate microphones in, refused images, track expiries.

Every image the node receives becomes one item, in stamp order (a replay or a camera driver may
deliver out of order), so its ``microphones_progress`` is announced in order after the images before it: an
`ImageWork` (decoded, to process) or a `SkippedImage` (refused or stale: only its progress is
announced). An `ExpireTracks` is queued when odometry arrives more than the tracker's timeout after the
last image's stamp while tracks exist (the camera went quiet: tracks must still time out, in the data's
own time), one at a time: the next only after the worker took it. It is processed where it was queued:
images that arrive after it are not sorted in front of it. An image leaves once odometry covers its stamp
or ``odom_wait`` wall seconds after its arrival. The queue counts the bytes of its decoded images
(:meth:`ImageWorkQueue.make_room` keeps them within a budget). Not thread-safe by itself: the node calls it
under its own condition, which :meth:`ImageWorkQueue.next` waits on. Times: stamps in s, arrival in
monotonic wall s.
"""

from collections import deque
from dataclasses import dataclass
import math
import time
from typing import Any, Callable, List, Tuple, Union

from dynarray_ros.core.odometry_intake import REANCHORED, REFUSED


@dataclass(frozen=True)
class ImageWork:
    """A decoded image to process: ``stamp`` s, ``decoded`` (DecodedImage), ``camera`` (CameraModel)."""

    stamp: float
    decoded: Any
    camera: Any
    arrival: float
    header_stamp: Any = None   # the stamp as received (published with its results, exactly)

    @property
    def nbytes(self) -> int:
        """Bytes of the decoded image (grey image and, for a Bayer image, its raw mosaic)."""
        arrays = (getattr(self.decoded, 'gray', None), getattr(self.decoded, 'mosaic', None))
        return sum(int(getattr(a, 'nbytes', 0)) for a in arrays)


@dataclass(frozen=True)
class SkippedImage:
    """An image not processed (refused or stale): only its progress is announced, in order."""

    stamp: float
    arrival: float
    header_stamp: Any = None


@dataclass(frozen=True)
class ExpireTracks:
    """No image for a while: expire the tracks at odometry stamp ``stamp`` s."""

    stamp: float
    arrival: float


WorkItem = Union[ImageWork, SkippedImage, ExpireTracks]
#: wall seconds between two checks while an image waits for odometry
POLL_S = 0.05
#: wall seconds an empty queue waits before it checks whether the node is stopping
IDLE_POLL_S = 0.2


class ImageWorkQueue:
    """The queue of `WorkItem` s (module docstring); ``len()`` is the number of items."""

    def __init__(self):
        self._items = deque()
        self.odometry_until = -math.inf   # newest odometry stamp, s
        self.last_image_stamp = math.inf  # stamp (s) of the latest image received (none yet: no expiry)
        self._expiry_queued = False
        self.nbytes = 0                   # bytes of the decoded images queued

    def __len__(self):
        return len(self._items)

    def make_room(self, max_len: int, max_bytes: float, nbytes: int) -> int:
        """Drop the oldest items until one more of ``nbytes`` fits ``max_len`` and ``max_bytes``; how many."""
        dropped = 0
        while self._items and (len(self._items) >= max_len or self.nbytes + nbytes > max_bytes):
            self.drop_oldest()
            dropped += 1
        return dropped

    def on_odometry(self, outcome: str, stamp: float, span, tracking: bool, timeout_s: float,
                    now: float) -> bool:
        """
        Take a `core.odometry_intake` outcome of a pose at ``stamp`` s: a refused pose covers nothing.

        A pose that re-anchored the buffer (``span``: its (oldest, newest) stamps) sets the coverage to the
        new timeline's newest stamp, even an earlier one; the rest is :meth:`covered_by_odometry`.
        """
        if outcome in REFUSED:
            return False
        if outcome == REANCHORED and span is not None:
            self.odometry_until = float(span[1])
        return self.covered_by_odometry(stamp, tracking, timeout_s, now)

    def add(self, item: WorkItem):
        """Queue an image item in stamp order (never in front of an expiry), an expiry at the end."""
        self.nbytes += item.nbytes if isinstance(item, ImageWork) else 0
        if isinstance(item, ExpireTracks):
            self._items.append(item)
            return
        i = len(self._items)
        while (i > 0 and self._items[i - 1].stamp > item.stamp
               and not isinstance(self._items[i - 1], ExpireTracks)):
            i -= 1
        self._items.insert(i, item)

    def image_received(self, stamp: float):
        """Note the stamp (s) of an image just received (the camera is not quiet)."""
        self.last_image_stamp = float(stamp)

    def covered_by_odometry(self, stamp: float, tracking: bool, timeout_s: float, now: float) -> bool:
        """
        Odometry up to ``stamp`` s has arrived; queue an `ExpireTracks` when the camera went quiet.

        ``tracking``: tracks exist; ``timeout_s``: the tracker's ``mic_timeout_s``; ``now``: wall time
        (monotonic s). Returns True when an expiry was queued.
        """
        self.odometry_until = max(self.odometry_until, stamp)
        if self._expiry_queued or not tracking or stamp - self.last_image_stamp <= timeout_s:
            return False
        self.add(ExpireTracks(stamp, now))
        self._expiry_queued = True
        return True

    def drop_oldest(self) -> WorkItem:
        """Remove and return the oldest item (the queue is full)."""
        return self._taken(self._items.popleft())

    def _taken(self, item: WorkItem) -> WorkItem:
        self.nbytes -= item.nbytes if isinstance(item, ImageWork) else 0
        if isinstance(item, ExpireTracks):
            self._expiry_queued = False
        return item

    def head(self) -> WorkItem:
        """Return the next item, left in the queue."""
        return self._items[0]

    def pop(self) -> WorkItem:
        """Remove and return the next item (an expiry taken lets the next one be queued)."""
        return self._taken(self._items.popleft())

    def skip_stale(self, now: float, max_lag: float) -> int:
        """
        Turn images that waited more than ``max_lag`` s into `SkippedImage` s; return how many.

        Only while a newer image waits: the newest image is always processed. ``max_lag`` <= 0: never.
        """
        if max_lag <= 0.0:
            return 0
        images: List[int] = [i for i, it in enumerate(self._items) if isinstance(it, ImageWork)]
        n = 0
        for i in images[:-1]:
            it = self._items[i]
            if now - it.arrival <= max_lag:
                break
            self._items[i] = SkippedImage(it.stamp, it.arrival, it.header_stamp)
            self.nbytes -= it.nbytes
            n += 1
        return n

    def next(self, cv, running: Callable[[], bool], odom_wait: float,
             max_lag: float) -> Tuple[Union[WorkItem, None], int]:
        """
        Block on ``cv`` (held) until the next item may go: ``(item, images skipped as stale)``.

        Stale images are skipped first (:meth:`skip_stale`); an image then waits for odometry up to
        ``odom_wait`` s after its arrival. The item is None once ``running()`` is False.
        """
        while running() and not self._items:
            cv.wait(IDLE_POLL_S)
        if not running():
            return None, 0
        stale = self.skip_stale(time.monotonic(), max_lag)
        head = self._items[0]
        deadline = head.arrival + odom_wait
        while (running() and isinstance(head, ImageWork) and self.odometry_until < head.stamp
               and time.monotonic() < deadline):
            cv.wait(min(POLL_S, max(1e-3, deadline - time.monotonic())))
        return (self.pop() if running() else None), stale
