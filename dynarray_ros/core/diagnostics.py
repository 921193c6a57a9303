# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Health bookkeeping shared by every node: counters, rates, latencies, a status level and key/values.

ROS-free: a node feeds it events and periodically turns :meth:`Diagnostics.status` into a
diagnostic_msgs/DiagnosticStatus (see ``ros.codecs.diagnostics.diagnostic_array``). Times are float seconds on
whatever clock the caller uses (the node clock, so replays with ``use_sim_time`` behave the same); every
method that needs "now" takes it as an argument.
"""

from collections import deque
from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from dynarray_ros.core.median import median

# diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}


class RateMeter:
    """
    Event rate over a sliding time window.

    The rate is the number of events in the last ``window_s`` divided by the window length (or by the time
    since the first event, while that is shorter), so bursts (e.g. a backlog published at once) do not
    show up as huge rates.

    Parameters
    ----------
    window_s : float
        Length of the window, s.

    """

    def __init__(self, window_s: float = 5.0):
        if not window_s > 0:
            raise ValueError(f'window_s must be positive, got {window_s}')
        self.window_s = float(window_s)
        self._events = deque()  # (time s, count)
        self._first = None
        self.total = 0

    def tick(self, now: float, n: int = 1) -> None:
        """Record ``n`` events at time ``now`` (s)."""
        if self._first is None:
            self._first = float(now)
        self._events.append((float(now), int(n)))
        self.total += int(n)
        self._trim(now)

    def _trim(self, now):
        while self._events and self._events[0][0] <= now - self.window_s:
            self._events.popleft()

    def rate(self, now: float) -> float:
        """Events per second (Hz) in the window ending at ``now``; 0.0 before any event."""
        if self._first is None:
            return 0.0
        self._trim(now)
        span = min(self.window_s, now - self._first)
        if span <= 0:
            return 0.0
        return sum(n for _, n in self._events) / span


class LatencyStats:
    """
    Median and 99th percentile of the most recent latencies.

    Parameters
    ----------
    capacity : int
        Number of most recent samples kept.

    """

    def __init__(self, capacity: int = 1000):
        self._values = deque(maxlen=int(capacity))
        self.count = 0
        self.maximum = -math.inf

    def add(self, seconds: float) -> None:
        """Record one latency, s (non-finite values are ignored)."""
        if math.isfinite(seconds):
            self._values.append(float(seconds))
            self.count += 1
            self.maximum = max(self.maximum, float(seconds))

    def median(self) -> float:
        """Median latency of the kept samples, s; NaN if none."""
        return median(self._values) if self._values else math.nan

    def p99(self) -> float:
        """99th percentile latency of the kept samples, s; NaN if none."""
        return float(np.percentile(self._values, 99)) if self._values else math.nan


@dataclass
class StatusReport:
    """One node's health: ``level`` (OK..STALE), ``name``, ``message``, ``hardware_id``, ``values``."""

    level: int
    name: str
    message: str
    hardware_id: str = ''
    values: List[Tuple[str, str]] = field(default_factory=list)


class WarningThrottle:
    """
    At most one log line per kind of warning every ``period_s`` seconds, counting what it held back.

    ``admit(key, now_s, period_s)`` returns ``None`` when the warning should not be logged now, else the
    number of warnings of that kind suppressed since the last one logged (0 for the first). ``now_s`` is
    any monotonic time in seconds.
    """

    def __init__(self):
        self._state: Dict[str, Tuple[float, int]] = {}  # key -> (last logged, suppressed since)

    def admit(self, key: str, now_s: float, period_s: float) -> Optional[int]:
        last, suppressed = self._state.get(key, (-math.inf, 0))
        if now_s - last >= period_s:
            self._state[key] = (now_s, 0)
            return suppressed
        self._state[key] = (last, suppressed + 1)
        return None


class Diagnostics:
    """
    Aggregates a node's counters, rates, latencies, conditions and values.

    Parameters
    ----------
    name : str
        Status name (e.g. ``"dynarray_ros: audio_capture"``).
    hardware_id : str
        Device or node identifier shown with the status.
    rate_window_s : float
        Window of the rate meters, s.
    hold_s : float
        How long a reported condition keeps the level raised after it was last reported, s.

    """

    def __init__(self, name: str, hardware_id: str = '', rate_window_s: float = 5.0, hold_s: float = 10.0):
        self.name = name
        self.hardware_id = hardware_id
        self.rate_window_s = rate_window_s
        self.hold_s = hold_s
        self.counters: Dict[str, int] = {}
        self.rates: Dict[str, RateMeter] = {}
        self.latencies: Dict[str, LatencyStats] = {}
        self.values: Dict[str, str] = {}
        self._conditions: Dict[str, Tuple[int, float]] = {}  # message -> (level, last time)

    def count(self, key: str, n: int = 1) -> int:
        """Add ``n`` to counter ``key`` (created at 0) and return the new value."""
        self.counters[key] = self.counters.get(key, 0) + int(n)
        return self.counters[key]

    def get(self, key: str) -> int:
        """Return the current value of counter ``key`` (0 if never counted)."""
        return self.counters.get(key, 0)

    def tick(self, key: str, now: float, n: int = 1) -> None:
        """Record ``n`` events of rate ``key`` at ``now`` (s)."""
        meter = self.rates.get(key)
        if meter is None:
            meter = self.rates[key] = RateMeter(self.rate_window_s)
        meter.tick(now, n)

    def rate(self, key: str, now: float) -> float:
        """Rate of ``key`` in Hz over the window ending at ``now``."""
        meter = self.rates.get(key)
        return meter.rate(now) if meter else 0.0

    def latency(self, key: str, seconds: float) -> None:
        """Record one latency sample of ``key``, s."""
        stats = self.latencies.get(key)
        if stats is None:
            stats = self.latencies[key] = LatencyStats()
        stats.add(seconds)

    def set_value(self, key: str, value) -> None:
        """Show ``key: value`` in the status (floats with 6 significant digits)."""
        self.values[key] = f'{value:.6g}' if isinstance(value, float) else str(value)

    def report(self, level: int, message: str, now: float) -> None:
        """Raise the status to ``level`` with ``message`` for ``hold_s`` after ``now`` (s)."""
        if level not in LEVEL_NAMES:
            raise ValueError(f'unknown diagnostic level {level}')
        self._conditions[message] = (level, float(now))

    def clear(self, message: Optional[str] = None) -> None:
        """Forget one reported condition (or all of them)."""
        if message is None:
            self._conditions.clear()
        else:
            self._conditions.pop(message, None)

    def level(self, now: float) -> int:
        """Highest level among conditions reported within ``hold_s`` before ``now``; OK if none."""
        self._expire(now)
        return max((lv for lv, _ in self._conditions.values()), default=OK)

    def _expire(self, now):
        for msg in [m for m, (_, t) in self._conditions.items() if now - t > self.hold_s]:
            del self._conditions[msg]

    def status(self, now: float) -> StatusReport:
        """Snapshot at ``now`` (s): level, message (active conditions, worst first), every key/value."""
        level = self.level(now)
        active = sorted(self._conditions.items(), key=lambda kv: (-kv[1][0], kv[0]))
        message = '; '.join(m for m, _ in active) if active else 'ok'
        values = [(k, str(v)) for k, v in sorted(self.counters.items())]
        for k, meter in sorted(self.rates.items()):
            values.append((f'{k} rate (Hz)', f'{meter.rate(now):.3f}'))
        for k, stats in sorted(self.latencies.items()):
            values.append((f'{k} latency median (s)', f'{stats.median():.6f}'))
            values.append((f'{k} latency p99 (s)', f'{stats.p99():.6f}'))
        values.extend(sorted(self.values.items()))
        return StatusReport(level=level, name=self.name, message=message, hardware_id=self.hardware_id,
                            values=values)
