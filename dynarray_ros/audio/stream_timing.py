# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Observed node-clock times of captured blocks, from PortAudio's stream clock or the callback arrival.

PortAudio reports times on its own stream clock (``stream.time``, ``inputBufferAdcTime``,
``currentTime``); the callback arrival is on ``time.monotonic_ns``. :class:`StreamTiming` keeps the offsets
from both clocks to the node clock, measured with the least-delay of a few paired readings and followed
by a low-pass that takes a clock step (NTP correction, suspend) at once, and turns a
:class:`~dynarray_ros.audio.block_queue.CapturedBlock` into the observed and latest possible node-clock
times of its first sample that :class:`~dynarray_ros.audio.capture_clock.CaptureClock` anchors to.
"""

from dataclasses import dataclass
import time
from typing import Callable

NS_PER_S = 1_000_000_000
# paired clock readings per measurement; the one with the shortest read-out is kept (least disturbed)
OFFSET_READINGS = 3
# seconds between offset measurements while blocks arrive: follows drift, costs three clock reads
REMEASURE_PERIOD_S = 1.0
# an offset change larger than this (ns) is a clock step, taken at once; smaller ones are smoothed
OFFSET_STEP_NS = 50_000_000
# the low-pass moves 1/OFFSET_SMOOTHING of the way to each new measurement
OFFSET_SMOOTHING = 10

SOURCE_ADC = 'portaudio_adc'
SOURCE_ARRIVAL = 'callback_arrival'


def follow_offset(old_ns: int, new_ns: int, step_ns: int = OFFSET_STEP_NS) -> int:
    """Low-pass a clock offset (ns) towards ``new_ns``; jump to it when it moved by more than ``step_ns``."""
    return new_ns if abs(new_ns - old_ns) > step_ns else old_ns + (new_ns - old_ns) // OFFSET_SMOOTHING


def measure_offsets(stream_time_s: Callable[[], float], now_ns: Callable[[], int],
                    monotonic_ns: Callable[[], int] = time.monotonic_ns):
    """
    (node clock - stream clock, node clock - monotonic clock), ns, from the quickest of a few readings.

    ``stream_time_s`` reads PortAudio's stream clock (s), ``now_ns`` the node clock (ns).
    """
    best = None
    for _ in range(OFFSET_READINGS):
        m0 = monotonic_ns()
        s = stream_time_s()
        r = now_ns()
        m1 = monotonic_ns()
        if best is None or m1 - m0 < best[0]:
            best = (m1 - m0, r - int(round(s * NS_PER_S)), r - (m0 + m1) // 2)
    return best[1], best[2]


@dataclass(frozen=True)
class BlockTime:
    """Node-clock times of a block's first sample, ns: ``observed`` and the ``latest`` possible one."""

    source: str
    observed_ns: int
    latest_ns: int


class StreamTiming:
    """
    Maps the times of one open stream's blocks to the node clock (see the module docstring).

    Parameters
    ----------
    stream_time_s : callable () -> float
        PortAudio's stream clock, s (``stream.time``).
    now_ns : callable () -> int
        The node clock, ns.
    input_latency_s : float
        The stream's input latency, s: arrival time minus this is the observation without ADC times.

    """

    def __init__(self, stream_time_s: Callable[[], float], now_ns: Callable[[], int], input_latency_s: float,
                 monotonic_s: Callable[[], float] = time.monotonic):
        self._stream_time_s = stream_time_s
        self._now_ns = now_ns
        self._monotonic_s = monotonic_s
        self.latency_ns = int(input_latency_s * NS_PER_S)
        self.adc_offset_ns, self.mono_offset_ns = measure_offsets(stream_time_s, now_ns)
        self._measured_at = monotonic_s()

    def refresh(self, now_s: float) -> None:
        """Re-measure the offsets if the last measurement is older than `REMEASURE_PERIOD_S` (monotonic s)."""
        if now_s - self._measured_at > REMEASURE_PERIOD_S:
            adc, mono = measure_offsets(self._stream_time_s, self._now_ns)
            self.adc_offset_ns = follow_offset(self.adc_offset_ns, adc)
            self.mono_offset_ns = follow_offset(self.mono_offset_ns, mono)
            self._measured_at = now_s

    def block_time(self, block, block_ns: int) -> BlockTime:
        """Return the node-clock times of the first sample of a `CapturedBlock` lasting ``block_ns``."""
        if block.adc_time and block.adc_time > 0 and block.callback_time and block.callback_time > 0:
            observed = int(round(block.adc_time * NS_PER_S)) + self.adc_offset_ns
            latest = int(round(block.callback_time * NS_PER_S)) + self.adc_offset_ns - block_ns
            return BlockTime(SOURCE_ADC, observed, latest)
        latest = block.arrival_ns + self.mono_offset_ns - block_ns
        return BlockTime(SOURCE_ARRIVAL, latest - self.latency_ns, latest)
