# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Which audio packets may be localized yet: the progress of the image stream that locates the microphones.

A mic_localizer announces, after every image it has finished, that image's stamp (``microphones_progress``),
and whether it published microphone positions of that stamp before (a *promise*). Positions and progress
travel separately, so a progress may arrive before the positions it promises: it is held, with every
progress after it, until positions of its stamp have arrived or ``mic_wait`` wall seconds have passed.

A packet may go once the applied progress reaches its stamp, or when the image stream is not alive (no
progress for ``mic_wait`` wall seconds, counted from the packet's arrival before the first progress), so
a stopped camera does not hold the audio up. Times: stamps in s (and the exact ns for matching),
wall times in monotonic s. Not thread-safe: the node calls it under its own lock.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Iterable, List

#: stamps (ns) of recent microphone positions remembered to recognise a kept promise
SEEN_STAMPS = 256


@dataclass(frozen=True)
class ProgressNote:
    """One received progress: image ``stamp`` s, ``stamp_ns``, ``promised`` positions, wall ``arrival`` s."""

    stamp: float
    stamp_ns: int
    promised: bool
    arrival: float

    def missed_message(self, mic_wait) -> str:
        """Say that the positions this progress promised did not arrive within ``mic_wait`` s."""
        return (f'microphones_progress at {self.stamp:.6f} s promised microphones that did not arrive '
                f'within mic_wait ({mic_wait} s); going on without them')


class ImageProgress:
    """The image progress a fusion node has applied, and the promises it still holds (module docstring)."""

    def __init__(self):
        self.progress = -math.inf       # stamp (s) up to which every image is done
        self.last_wall = -math.inf      # wall time (s) of the last progress received
        self._pending = deque()         # ProgressNote not applied yet, in arrival order
        self._seen = deque(maxlen=SEEN_STAMPS)

    def on_progress(self, stamp: float, stamp_ns: int, promised: bool, now: float, mic_wait: float):
        """Take a progress received at wall ``now``; return the notes whose promise timed out (`apply`)."""
        self._pending.append(ProgressNote(float(stamp), int(stamp_ns), bool(promised), float(now)))
        self.last_wall = float(now)
        return self.apply(now, mic_wait)

    def on_microphones(self, stamps_ns: Iterable[int], now: float, mic_wait: float):
        """Take the stamps (ns) of microphone positions received; return timed-out notes (`apply`)."""
        self._seen.extend(int(s) for s in stamps_ns)
        return self.apply(now, mic_wait)

    def apply(self, now: float, mic_wait: float) -> List[ProgressNote]:
        """
        Advance the progress over the pending notes whose promise is kept (or has timed out).

        Returns the notes applied although the positions they promised did not arrive within
        ``mic_wait`` s (the caller reports them).
        """
        missed = []
        while self._pending:
            note = self._pending[0]
            if note.promised and note.stamp_ns not in self._seen:
                if now - note.arrival < mic_wait:
                    break
                missed.append(note)
            self._pending.popleft()
            self.progress = max(self.progress, note.stamp)
        return missed

    def covers(self, stamp: float) -> bool:
        """Tell whether every image up to ``stamp`` (s) is done."""
        return self.progress >= stamp

    def alive(self, now: float, arrival: float, mic_wait: float) -> bool:
        """Tell whether the image stream advanced under ``mic_wait`` s ago (before any: since ``arrival``)."""
        since = arrival if self.last_wall == -math.inf else self.last_wall
        return now - since < mic_wait
