# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
When the fusion node extracts sources: by wall time, not after every packet.

Source extraction (clusters, sub-cell refinement: 5-40 ms on the shipped grid) costs more than a packet's
core on a small computer, so a node that runs it after every packet falls behind when packets come fast
(a replay at 20x real time: 107 packets/s). `ExtractionSchedule` lets it run at most once per ``period``
wall seconds, counted from the start of the previous extraction, and at the latest one ``period`` after
the newest used packet (a *trailing* extraction, so the evidence of the last packet of a burst is always
extracted). ``period`` 0: after every used packet.

The trade-off: a packet whose extraction is deferred has its evidence in the grid at once, but the
source it adds is published up to ``period`` later; the CPU of extraction is bounded by its cost times
``1 / period`` whatever the packet rate. At 1x real time with 186 ms packets a period below the packet
duration extracts after nearly every packet. Times are monotonic wall seconds.
"""

import math
from typing import Optional


class ExtractionSchedule:
    """
    The wall-time schedule of source extraction (module docstring).

    Parameters
    ----------
    period : float
        Wall seconds between the starts of two extractions (>= 0; 0: after every used packet).

    """

    def __init__(self, period: float):
        period = float(period)
        if not period >= 0.0:
            raise ValueError(f'period must be >= 0 s, got {period}')
        self.period = period
        self.pending = False        # a used packet's evidence has not been extracted yet
        self._last = -math.inf      # wall start of the previous extraction

    def packet_used(self):
        """Note a used packet: its evidence waits for an extraction."""
        self.pending = True

    def due(self, now: float) -> bool:
        """Tell whether an extraction is due at wall time ``now``: evidence pending and the period over."""
        return self.pending and now - self._last >= self.period

    def wait_s(self, now: float) -> Optional[float]:
        """Wall seconds until the pending extraction is due (0: now), or None when nothing is pending."""
        if not self.pending:
            return None
        return max(0.0, self._last + self.period - now)

    def extracted(self, start: float):
        """Note an extraction that started at wall time ``start`` (it covers every packet used before)."""
        self.pending = False
        self._last = float(start)

    def reset(self):
        """Forget the previous extraction: the next used packet is extracted at once."""
        self.pending = False
        self._last = -math.inf
