# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Audio stream health from packet stamps: gaps, stamps going backwards, duplicates, a wrong sample rate.

Each packet's ``header.stamp`` is the time of its first sample, so packet ``k + 1`` should start where
packet ``k`` ends: ``t_{k+1} = t_k + n_k / sample_rate``.  ``AudioStreamMonitor.check`` classifies every
packet against that expectation:

- ``ok``: within half a packet of the expected start (jitter and slow clock drift are fine);
- ``gap``: later than expected by more than half a packet (and at most ``jump_s``); ``dropped`` = the
  whole packets missing (rounded); the packet itself is good and is used;
- ``ahead``: later than expected by more than ``jump_s``: a jump of the source's clock (one absurd
  stamp), refused, so it neither adds to the packets missed nor moves the stream;
- ``overlap``: earlier than expected by more than half a packet but after the previous stamp (the packets
  overlap in time); used, counted;
- ``duplicate``: the same stamp as the previous packet (a re-sent packet): refused;
- ``backwards``: before the previous stamp: refused.  When ``resync_after`` consecutive packets refused
  ``backwards`` or ``ahead`` are consistent with each other (a restarted source, a looping replay, a
  long outage), the stream is re-anchored on them and the packet is classed ``resync`` (used): the
  stream recovers on the ``resync_after``-th packet of the new timeline;
- ``rate_mismatch``: an otherwise ok packet when, over the last ``rate_window_s`` seconds of gap-free
  stream, the samples per second of stamp time differ from ``sample_rate`` by more than
  ``rate_tolerance`` (relative); ``measured_rate`` says what the stamps imply.  Used, counted, reported
  at most once per window.

Times in seconds, rates in Hz.  No ROS import: the fusion node calls it per packet.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Optional

OK = 'ok'
GAP = 'gap'
OVERLAP = 'overlap'
DUPLICATE = 'duplicate'
BACKWARDS = 'backwards'
AHEAD = 'ahead'
RESYNC = 'resync'
RATE_MISMATCH = 'rate_mismatch'
KINDS = (OK, GAP, OVERLAP, DUPLICATE, BACKWARDS, AHEAD, RESYNC, RATE_MISMATCH)
#: kinds whose packet should not be used
REFUSED = (DUPLICATE, BACKWARDS, AHEAD)
#: s of stamps a packet may start after the expected time and still be a gap: an audio stream that
#: paused longer than this re-anchors after ``resync_after`` packets instead of counting packets missed
AUDIO_TIME_JUMP_S = 5.0


@dataclass(frozen=True)
class StreamEvent:
    """
    Classification of one packet.

    Attributes
    ----------
    kind : str
        One of ``KINDS``.
    message : str
        A warning naming the problem ('' when ok).
    dropped : int
        Packets missing before this one (``gap`` only).
    measured_rate : float or None
        Hz implied by the stamps over the rate window, once the window is full.

    """

    kind: str
    message: str = ''
    dropped: int = 0
    measured_rate: Optional[float] = None

    @property
    def use(self):
        """True when the packet may be used."""
        return self.kind not in REFUSED


class AudioStreamMonitor:
    """
    Classify audio packets by their stamps (see the module docstring).

    Parameters
    ----------
    sample_rate : float
        Nominal sample rate, Hz.
    packet_samples : int or None
        Nominal samples per packet (only used to describe gaps; each packet's own length is used for
        the expected next stamp).
    rate_window_s : float
        Gap-free stream time (s) over which the sample rate is measured.
    rate_tolerance : float
        Relative deviation of the measured rate that is reported.
    resync_after : int
        Consecutive refused but mutually consistent packets after which the stream is re-anchored.
    jump_s : float
        s after the expected stamp beyond which a packet is ``ahead`` (a clock jump), not a gap.

    Attributes
    ----------
    counts : dict[str, int]
        Packets of each kind; ``'dropped_packets'`` sums the missing packets of every gap.

    """

    def __init__(self, sample_rate, packet_samples=None, rate_window_s=10.0, rate_tolerance=0.005,
                 resync_after=3, jump_s=AUDIO_TIME_JUMP_S):
        self.sample_rate = float(sample_rate)
        if not (math.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(f'sample_rate must be a positive number of Hz, got {sample_rate}')
        self.packet_samples = None if packet_samples is None else int(packet_samples)
        if self.packet_samples is not None and self.packet_samples < 1:
            raise ValueError(f'packet_samples must be >= 1, got {packet_samples}')
        if not rate_window_s > 0 or not rate_tolerance > 0:
            raise ValueError('rate_window_s and rate_tolerance must be > 0')
        if int(resync_after) < 1:
            raise ValueError(f'resync_after must be >= 1, got {resync_after}')
        if not jump_s > 0:
            raise ValueError(f'jump_s must be > 0, got {jump_s}')
        self.jump_s = float(jump_s)
        self.rate_window_s = float(rate_window_s)
        self.rate_tolerance = float(rate_tolerance)
        self.resync_after = int(resync_after)
        self.counts = dict.fromkeys(KINDS, 0)
        self.counts['dropped_packets'] = 0
        self.last_measured_rate = None
        self.reset()

    def reset(self):
        """Forget the stream (the next packet anchors it); counts are kept."""
        self._last_stamp = None
        self._expected = None
        self._window = deque()       # (stamp, cumulative samples) of the current gap-free run
        self._samples = 0
        self._refused = []           # consecutive refused (stamp, n_samples)
        self._rate_reported_at = -math.inf

    def _anchor(self, stamp, n):
        self._last_stamp = stamp
        self._expected = stamp + n / self.sample_rate
        self._window.clear()
        self._samples = n
        self._window.append((stamp, 0))

    def _measure(self, stamp):
        """Hz over the gap-free run when it spans the window (packet starts: stamps vs sample counts)."""
        t_now, s_now = stamp, self._samples
        while len(self._window) > 2 and t_now - self._window[1][0] >= self.rate_window_s:
            self._window.popleft()
        t0, s0 = self._window[0]
        if t_now - t0 < self.rate_window_s or s_now <= s0:
            return None
        return (s_now - s0) / (t_now - t0)

    def _refuse(self, stamp, n, half):
        """Class a packet before the previous one or a jump ahead; re-anchor on a consistent run of them."""
        kind = (DUPLICATE if stamp == self._last_stamp else BACKWARDS if stamp < self._last_stamp
                else AHEAD)
        refused = self._refused
        if refused and not abs(stamp - refused[-1][0] - refused[-1][1] / self.sample_rate) <= half:
            refused.clear()
        refused.append((stamp, n))
        if kind != DUPLICATE and len(refused) >= self.resync_after:
            first, step = refused[0][0], refused[0][0] - self._last_stamp
            self._anchor(stamp, n)
            self._refused = []
            self.counts[RESYNC] += 1
            return StreamEvent(RESYNC, f'audio stream re-anchored at {stamp:.6f} s after {len(refused)} '
                                       f'consistent packets starting {first:.6f} s ({step:+.3f} s from '
                                       f'the stream): the source restarted or a replay looped')
        self.counts[kind] += 1
        if kind == DUPLICATE:
            return StreamEvent(kind, f'audio stamp {stamp:.6f} s repeats the previous packet\'s: refused '
                                     f'as a duplicate')
        if kind == AHEAD:
            return StreamEvent(kind, f'audio stamp {stamp:.6f} s is {stamp - self._expected:.3f} s after the '
                                     f'expected {self._expected:.6f} s (more than jump_s {self.jump_s:g} s): '
                                     f'a clock jump, refused until {self.resync_after} consistent packets '
                                     f'follow')
        return StreamEvent(kind, f'audio stamp {stamp:.6f} s is {self._last_stamp - stamp:.6f} s before '
                                 f'the previous packet\'s ({self._last_stamp:.6f} s): refused')

    def check(self, stamp, n_samples):
        """
        Classify a packet starting at ``stamp`` (s) with ``n_samples`` samples; returns a ``StreamEvent``.

        A non-finite stamp or a non-positive length is classed ``backwards`` (refused) with its reason.
        """
        stamp = float(stamp)
        n = int(n_samples)
        if not math.isfinite(stamp) or n < 1:
            self.counts[BACKWARDS] += 1
            return StreamEvent(BACKWARDS, f'audio packet with stamp {stamp!r} and {n} samples refused')
        duration = n / self.sample_rate
        if self._last_stamp is None:
            self._anchor(stamp, n)
            self.counts[OK] += 1
            return StreamEvent(OK)
        half = 0.5 * duration
        if stamp <= self._last_stamp or stamp - self._expected > self.jump_s:
            return self._refuse(stamp, n, half)
        self._refused = []
        offset = stamp - self._expected
        if offset > 0.5 * duration:
            per_packet = (self.packet_samples or n) / self.sample_rate
            dropped = max(1, int(round(offset / per_packet)))
            self.counts[GAP] += 1
            self.counts['dropped_packets'] += dropped
            self._anchor(stamp, n)
            return StreamEvent(GAP, f'audio gap: {offset:.4f} s missing before {stamp:.6f} s (about '
                                    f'{dropped} packet{"s" if dropped != 1 else ""} dropped)', dropped)
        if offset < -0.5 * duration:
            self.counts[OVERLAP] += 1
            self._anchor(stamp, n)
            return StreamEvent(OVERLAP, f'audio packet at {stamp:.6f} s starts {-offset:.4f} s before the '
                                        f'previous one ended: the packets overlap')
        self._last_stamp = stamp
        self._expected = stamp + duration
        self._window.append((stamp, self._samples))
        rate = self._measure(stamp)
        self._samples += n
        if rate is not None:
            self.last_measured_rate = rate
            if (abs(rate / self.sample_rate - 1.0) > self.rate_tolerance
                    and stamp - self._rate_reported_at >= self.rate_window_s):
                self._rate_reported_at = stamp
                self.counts[RATE_MISMATCH] += 1
                return StreamEvent(RATE_MISMATCH, f'audio sample rate {self.sample_rate:g} Hz disagrees with '
                                                  f'the stamps: {rate:.1f} Hz measured over the last '
                                                  f'{self.rate_window_s:g} s', measured_rate=rate)
        self.counts[OK] += 1
        return StreamEvent(OK, measured_rate=rate)
