# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Stamps of captured audio blocks: a sample counter anchored to observed acquisition times.

A capture device delivers blocks whose first samples have consecutive indices (0, n, 2n, ...). Each block
also comes with an *observed* time of its first sample on the node clock: PortAudio's ADC time mapped to
the node clock, or, when the host gives no ADC time, the callback arrival time minus the block duration.
Observed times jitter by tens of milliseconds (callbacks arrive in bursts); the sample counter does not.

:class:`CaptureClock` therefore stamps block ``k`` as ``anchor + index_k / sample_rate`` in integer
nanoseconds, so consecutive stamps differ by exactly the block duration (to 1 ns of rounding), and only
uses the observed times to place the anchor:

- start-up: the first ``warmup`` blocks are held back and the anchor is the median of their
  ``observed - index / sample_rate``;
- causality: when the caller also gives the *latest* possible time of each block's first sample (the
  callback time minus the block duration), observations that are later than that are not first-sample
  times. Some hosts (PortAudio's ALSA host API, measured through the PulseAudio plug-in) report the time
  of the block's *end* as ``inputBufferAdcTime``; if the latest warm-up observation is late by more than a
  quarter and at most 1.25 block durations the observations are taken as end-of-block times and shifted
  back by one block
  (``convention = 'end_of_block'``), if later still they are shifted to the causal limit
  (``'causal_limit'``);
- drift (device crystal vs. node clock): while the running median of the error stays within
  ``tolerance_s`` nothing changes; beyond it the anchor is slewed by at most ``max_slew_ppm`` of a block
  duration per block (stamp spacing then differs from nominal by at most that) until the error is back
  under a quarter of the tolerance. The dead band and the median window must cover the wander of the
  observed times: measured through PulseAudio's ALSA plug-in (null sink monitor) the ADC times wander by
  up to +-0.12 s for several seconds whenever a playback stream starts or stops, while the samples stay
  perfectly continuous, hence the defaults (0.25 s, 64 blocks = 12 s at 11025 Hz / 2048). On hardware
  with accurate ADC times a smaller tolerance keeps stamps closer to the node clock;
- discontinuities: samples lost by the device (an input overflow, a stream restart) show up as a jump of
  the observed times. When the caller flags a discontinuity, or the running median error exceeds
  ``step_s``, the anchor is re-placed (a *step*) and the jump is reported as a gap.
"""

from collections import deque
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, List, Tuple

import numpy as np

NS_PER_S = 1_000_000_000


@dataclass
class ClockStep:
    """A re-placed anchor: ``at_index`` (sample), ``jump_ns`` (stamp change beyond nominal), ``reason``."""

    at_index: int
    jump_ns: int
    reason: str


class CaptureClock:
    """
    Gap-free stamps for consecutive audio blocks (see the module docstring).

    Parameters
    ----------
    sample_rate : float
        Nominal sample rate, Hz.
    warmup : int
        Blocks held back at start to place the anchor (>= 1); enough to get past a start-up backlog.
    tolerance_s : float
        Dead band of the error between stamps and observed times, s.
    step_s : float
        Error beyond which the anchor is re-placed instead of slewed, s.
    max_slew_ppm : float
        Largest anchor correction per block, in parts per million of the block duration.
    history : int
        Blocks in the running median of the error.

    """

    def __init__(self, sample_rate: float, warmup: int = 8, tolerance_s: float = 0.25, step_s: float = 1.0,
                 max_slew_ppm: float = 500.0, history: int = 64):
        if not sample_rate > 0:
            raise ValueError(f'sample_rate must be positive, got {sample_rate}')
        if int(warmup) < 1:
            raise ValueError(f'warmup must be >= 1 block, got {warmup}')
        if not 0 <= tolerance_s < step_s:
            raise ValueError(f'need 0 <= tolerance_s < step_s, got {tolerance_s}, {step_s}')
        self.sample_rate = float(sample_rate)
        # exact rational rate so index -> ns is integer arithmetic (no float rounding growth over hours)
        self._rate = Fraction(self.sample_rate).limit_denominator(1000)
        self.warmup = int(warmup)
        self.tolerance_ns = int(tolerance_s * NS_PER_S)
        self.step_ns = int(step_s * NS_PER_S)
        self.max_slew_ppm = float(max_slew_ppm)
        self.anchor_ns = None
        self._pending: List[Tuple[Any, int, int, int]] = []
        self._errors = deque(maxlen=int(history))
        self.steps: List[ClockStep] = []
        self.slew_total_ns = 0
        self.last_error_ns = 0
        self.bias_ns = 0
        self.convention = 'first_sample'
        self.causality_violations = 0
        self._slewing = False

    def offset_ns(self, index: int) -> int:
        """Nanoseconds from sample 0 to sample ``index`` at the nominal rate (exact, rounded to 1 ns)."""
        q = Fraction(int(index) * NS_PER_S) / self._rate
        return int(q.numerator * 2 + q.denominator) // (2 * q.denominator)  # round half up

    @property
    def anchored(self) -> bool:
        """Whether the anchor is placed (after the warm-up)."""
        return self.anchor_ns is not None

    def push(self, item, index: int, frames: int, observed_ns: int, discontinuity: bool = False,
             latest_ns=None) -> list:
        """
        Offer one block; return the blocks that are ready, as ``[(item, stamp_ns), ...]`` in order.

        Parameters
        ----------
        item : any
            The caller's block (returned with its stamp).
        index : int
            Sample index of the block's first sample (counting from the stream start).
        frames : int
            Samples in the block.
        observed_ns : int
            Observed node-clock time of the block's first sample, ns.
        discontinuity : bool
            The device reports samples lost before this block (e.g. PortAudio input overflow).
        latest_ns : int, optional
            Latest physically possible node-clock time of the first sample, ns (callback time minus the
            block duration); used in the warm-up to detect late observation conventions.

        """
        if not self.anchored:
            self._pending.append((item, int(index), int(frames), int(observed_ns), latest_ns))
            if len(self._pending) < self.warmup:
                return []
            return self._place_anchor()
        stamp = self._stamp(int(index), int(frames), int(observed_ns) + self.bias_ns, discontinuity)
        if latest_ns is not None and stamp > latest_ns + self.tolerance_ns:
            self.causality_violations += 1  # stamped later than the block could have started
        return [(item, stamp)]

    def flush(self) -> list:
        """Stamp blocks still held in the warm-up (with the anchor they give so far)."""
        return self._place_anchor() if self._pending else []

    def _place_anchor(self):
        pending = self._pending
        if all(p[4] is not None for p in pending):
            # the latest block counts: blocks delivered from a start-up backlog look causal whatever the
            # convention, blocks delivered as soon as they are complete do not
            late = int(max(obs - latest for _, _, _, obs, latest in pending))
            block_ns = int(np.median([self.offset_ns(frames) for _, _, frames, _, _ in pending]))
            if late > 0.25 * block_ns:
                if late <= 1.25 * block_ns:
                    self.bias_ns, self.convention = -block_ns, 'end_of_block'
                else:
                    self.bias_ns, self.convention = -late, 'causal_limit'
        self.anchor_ns = int(np.median([obs + self.bias_ns - self.offset_ns(idx)
                                        for _, idx, _, obs, _ in pending]))
        ready = [(p[0], self.anchor_ns + self.offset_ns(p[1])) for p in pending]
        self._pending = []
        return ready

    def _stamp(self, index, frames, observed_ns, discontinuity):
        predicted = self.anchor_ns + self.offset_ns(index)
        error = observed_ns - predicted
        self.last_error_ns = error
        if discontinuity:
            # this block's own observation is the best evidence of where it really starts
            self._step(index, error, 'device reported lost samples')
            return self.anchor_ns + self.offset_ns(index)
        self._errors.append(error)
        median = int(np.median(self._errors))
        if abs(median) > self.step_ns:
            self._step(index, median, f'stamps off the observed times by {median / 1e9:+.3f} s')
        elif self._slewing or abs(median) > self.tolerance_ns:
            # hysteresis: once outside the dead band, slew back to a quarter of it, not just to its edge
            self._slewing = abs(median) > self.tolerance_ns // 4
            block_ns = self.offset_ns(index + frames) - self.offset_ns(index)
            limit = max(1, int(block_ns * self.max_slew_ppm * 1e-6))
            slew = int(np.clip(median, -limit, limit)) if self._slewing else 0
            self.anchor_ns += slew
            self.slew_total_ns += slew
            self._errors = deque((e - slew for e in self._errors), maxlen=self._errors.maxlen)
        return self.anchor_ns + self.offset_ns(index)

    def _step(self, index, jump_ns, reason):
        self.anchor_ns += int(jump_ns)
        self._errors.clear()
        self._slewing = False
        self.steps.append(ClockStep(at_index=int(index), jump_ns=int(jump_ns), reason=reason))
