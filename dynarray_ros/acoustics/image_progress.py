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
a stopped camera does not hold the audio up.

Time it survives: a progress stamp far ahead of or behind the progress (`core.timeline`, ``jump_s``) is
refused until ``confirm`` consistent ones re-anchor it (a looped replay: the progress may then go back).
A camera whose clock runs behind the audio's (or an image stream that cannot catch up) never holds the
audio for good: a packet waits at most ``timeout`` wall seconds (`gate`); after one such timeout the gate
lets packets pass without waiting until the progress covers a packet's stamp again. `clock_offset` is the
newest audio stamp minus the progress (what the audio is ahead of the images). Times: stamps in s (and
the exact ns for matching), wall times in monotonic s. Not thread-safe: the node calls it under its own
lock.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Iterable, List, Tuple

from dynarray_ros.core.timeline import DEFAULT_CONFIRM, REANCHOR, Timeline

#: stamps (ns) of recent microphone positions remembered to recognise a kept promise
SEEN_STAMPS = 256
#: s of stamps the progress may jump ahead or back before it is held for confirmation
PROGRESS_JUMP_S = 5.0
#: gate verdicts: the packet goes (images done or stream not alive), waits, or timed out (goes, counted)
GO, WAIT, TIMEOUT = 'go', 'wait', 'timeout'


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
    """
    The image progress a fusion node has applied, and the promises it still holds (module docstring).

    Parameters
    ----------
    jump_s : float
        s a progress stamp may jump ahead or back before it is held for confirmation.
    confirm : int
        Consecutive consistent progress stamps that re-anchor the progress.

    """

    def __init__(self, jump_s: float = PROGRESS_JUMP_S, confirm: int = DEFAULT_CONFIRM):
        self.progress = -math.inf       # stamp (s) up to which every image is done
        self.last_wall = -math.inf      # wall time (s) of the last progress received
        self.newest_audio = -math.inf   # stamp (s) of the newest audio packet queued
        self.bypassing = False          # a packet timed out: packets pass until the progress covers one
        self.timeline = Timeline('microphones_progress', jump_s, jump_s, confirm)
        self._pending = deque()         # ProgressNote not applied yet, in arrival order
        self._seen = deque(maxlen=SEEN_STAMPS)
        self._reports: List[Tuple[str, str]] = []

    def on_progress(self, stamp: float, stamp_ns: int, promised: bool, now: float, mic_wait: float):
        """
        Take a progress received at wall ``now``; return the notes whose promise timed out (`apply`).

        A progress stamp refused by the timeline, or one that re-anchors it, is reported (`take_reports`).
        """
        verdict = self.timeline.judge(stamp)
        self.last_wall = float(now)
        if verdict.kind == REANCHOR:
            self._pending.clear()   # promises of the old timeline are void
            self.progress = max(verdict.held)
            self._reports.append(('image progress re-anchors', verdict.message))
            return []
        if not verdict.take:
            self._reports.append(('image progress time jumps', verdict.message + '; not applied'))
            return self.apply(now, mic_wait)
        self._pending.append(ProgressNote(float(stamp), int(stamp_ns), bool(promised), float(now)))
        return self.apply(now, mic_wait)

    def take_reports(self) -> List[Tuple[str, str]]:
        """Return and forget the (warning key, message) of refused or re-anchoring progress stamps."""
        out, self._reports = self._reports, []
        return out

    def note_audio(self, stamp: float):
        """Note an audio packet stamped ``stamp`` s that the fusion node queued (for `clock_offset`)."""
        stamp = float(stamp)
        # a stamp far behind is a looped audio stream (the stream check re-anchored it): follow it
        if stamp > self.newest_audio or self.newest_audio - stamp > self.timeline.max_behind_s:
            self.newest_audio = stamp

    def clock_offset(self) -> float:
        """Return how far (s) the newest audio stamp is ahead of the image progress (nan before both)."""
        if self.progress == -math.inf or self.newest_audio == -math.inf:
            return math.nan
        return self.newest_audio - self.progress

    def gate(self, stamp: float, now: float, arrival: float, waiting_since: float, mic_wait: float,
             timeout: float) -> str:
        """
        May the packet stamped ``stamp`` s go: GO, WAIT or TIMEOUT (it goes; the caller reports it).

        ``arrival``: its wall arrival; ``waiting_since``: wall time it started waiting for the images;
        ``timeout``: the longest wait (s). After a TIMEOUT packets GO until the progress covers one again.
        """
        if self.covers(stamp):
            self.bypassing = False
            return GO
        if self.bypassing or not self.alive(now, arrival, mic_wait):
            return GO
        if now - waiting_since >= timeout:
            self.bypassing = True
            return TIMEOUT
        return WAIT

    def timeout_message(self, stamp: float, timeout: float) -> str:
        """Say that a packet stamped ``stamp`` s stopped waiting for an image stream behind it."""
        return (f'image progress at {self.progress:.6f} s did not reach the packet stamp {stamp:.6f} s in '
                f'{timeout:g} s (audio {stamp - self.progress:.3f} s ahead of the images: a camera clock '
                f'behind the audio clock, or images that cannot catch up); packets go on without waiting '
                f'until the progress covers one again')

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
