# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Pacing a simulated timeline against the wall clock, at a chosen rate.

Simulated time ``t`` is due at wall time ``wall0 + (t - sim0) / rate_factor``. When the caller falls
behind by more than `MAX_LAG_S` (rendering cannot keep up), the pacer re-anchors at the current wall time
instead of letting the caller burst to catch up: the simulated clock slows down and its stamps stay
consistent; :attr:`RealTimePacer.achieved_rate` says how fast it really went.
"""

import math
import time
from typing import Callable

# s behind the wall clock beyond which the simulated clock is slowed down instead of caught up
MAX_LAG_S = 0.5
# wall s after which the achieved rate is reported (before, one slow first step would dominate it)
RATE_SETTLE_S = 1.0


class RealTimePacer:
    """
    Waits until each simulated time is due (see the module docstring).

    Parameters
    ----------
    rate_factor : float
        Simulated seconds per wall second (> 0).
    clock, sleep : callable
        Wall clock (s) and sleep (s); ``time.monotonic`` and ``time.sleep`` by default.

    """

    def __init__(self, rate_factor: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        if not rate_factor > 0:
            raise ValueError(f'rate_factor must be positive, got {rate_factor}')
        self.rate_factor = float(rate_factor)
        self._clock = clock
        self._sleep = sleep
        self._wall0 = self._wall_start = clock()
        self._sim0 = 0.0
        self.achieved_rate = math.nan

    def wait_for(self, t: float) -> None:
        """Return when simulated time ``t`` (s) is due; re-anchor instead when more than `MAX_LAG_S` late."""
        lag = self._clock() - (self._wall0 + (t - self._sim0) / self.rate_factor)
        if lag < 0:
            self._sleep(-lag)
        elif lag > MAX_LAG_S:
            self._wall0, self._sim0 = self._clock(), t

    def done(self, t: float) -> None:
        """Record that simulated time ``t`` (s) has been played (updates :attr:`achieved_rate`)."""
        elapsed = self._clock() - self._wall_start
        if elapsed > RATE_SETTLE_S:
            self.achieved_rate = t / elapsed
