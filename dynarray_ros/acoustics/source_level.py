# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Source level: how loud a located source is, from the cross-power that PHAT takes out, and the rank it gives.

Why: GCC-PHAT weighs every frequency bin alike, so a source's evidence (its log-odds, its energy ``E``)
grows with the number of bins it dominates, not with its power. A weaker source whose power is spread over
more bins outscores a louder one: in ``bench/model_mismatch.py``'s ``second`` condition (another signal
6 dB weaker), the louder source was listed, but second, in 10 of 60 scenes with the wireless microphones.

The level at a point ``x``: each pair's un-whitened cross-power spectrum (``gcc_phat.cross_power_spectra``),
summed per microphone geometry as the floor-reflection store sums its tables, gives the pair's
cross-covariance at the direct-path delay from ``x``. For the direct sound of a source at ``x`` that is the
product of its RMS amplitudes at the two microphones, ``p^2 / (r_a r_b)`` in free field (``p`` its RMS
amplitude at 1 m, ``r`` its distances), so ``r_a r_b`` times it estimates ``p^2``. The level is the median
of those estimates over every stored (geometry, pair): a pair where other sound or the room's reverberation
adds or takes cross-power at that delay does not carry it. Units: the channels' mean square (full scale 1)
over the band, at 1 m; ``level_db`` is ``10 log10`` of it (dB re full scale at 1 m).

Ranking (``rank_by_level``): a further source of explaining away whose level is at least ``level_lead``
times the first's is put first. Measured with the wireless microphones on seeds 0-59 of
``bench/model_mismatch.py``: in the ``second`` condition the louder sources listed second held 1.58-13.9
times the first entry's level, the weaker second sources listed after the first 0.18-0.58 times; the false
further sources of the one-source conditions 0.29-0.97 times; but a false further source in the simulated
world of the node tests held 1.25-2 times, so the lead (2) does not sit in that gap and the louder source
at 1.58 times stays second. Only further sources compete: an entry that
explaining away did not confirm can be a ghost where shells cross, and such a point far from the
microphones can be "louder" than the source (the room's reverberant cross-power times its larger ``r_a
r_b``): with those competing at the same lead, 1-4 of the 60 localizations (wireless or robot only) of the
cardioid, 10 cm source, 0 dB and gain conditions moved to a wrong point (at a lead of 1, 4-8 of every
one-source condition).

Reading: each (geometry, pair)'s cross-correlation is the inverse FFT of its summed spectrum, zero-padded
to ``UPSAMPLE`` times the packet length, kept (float32) for the delays its pairs can have (a source's delay
on a pair is at most the microphones' distance over c, here over a speed ``SPEED_SLACK`` slower), built on
the first read after its geometry changed and read with linear interpolation. Memory per geometry: the
summed spectra (complex64, n_pairs * n_used) and, once read, the tables (n_pairs * (2 U fs d / (0.8 c) +
5) float32, d the farthest pair's distance); 28 pairs of 1024 bins, 6 m at 11025 Hz: 229 + 216 kB.
"""

from collections import deque
from typing import List, Optional, Sequence

import numpy as np
import scipy.fft

#: cross-correlation tables are this many times oversampled: a quarter sample of delay (0.8 cm of path at
#: 11025 Hz), between which linear interpolation loses at most 8 % of a component at Nyquist, 2 % at half
UPSAMPLE = 4
#: the tables reach the delays of a speed of sound this fraction below the store's (the largest
#: ``air.speed_range`` the speed search accepts)
SPEED_SLACK = 0.2


class _Geometry:
    """One microphone geometry: its pairs' positions (p, 3) m, summed cross-power (p, n_used), packets."""

    __slots__ = ('pos_a', 'pos_b', 'bins', 'n_fft', 'power', 'n_packets', 'reach', '_table')

    def __init__(self, pos_a, pos_b, bins, n_fft, power, sample_rate, speed_of_sound):
        self.pos_a, self.pos_b, self.bins, self.n_fft = pos_a, pos_b, bins, n_fft
        self.power = np.array(power, dtype=np.complex64)
        self.n_packets = 1
        # table samples each side of zero delay: the farthest pair's distance over the slowest speed
        # searched (two samples spare), at most half the transform
        farthest = float(np.max(np.linalg.norm(pos_b - pos_a, axis=1)))
        slowest = speed_of_sound * (1.0 - SPEED_SLACK)
        self.reach = min(int(np.ceil(farthest / slowest * UPSAMPLE * sample_rate)) + 2,
                         UPSAMPLE * n_fft // 2 - 1)
        self._table = None

    def same_as(self, pos_a, pos_b, bins, n_fft):
        return (n_fft == self.n_fft and pos_a.shape == self.pos_a.shape and np.array_equal(pos_a, self.pos_a)
                and np.array_equal(pos_b, self.pos_b) and np.array_equal(bins, self.bins))

    def add(self, power):
        self.power += power
        self.n_packets += 1
        self._table = None

    def table(self):
        """Mean cross-correlation (p, 2 reach + 1) float32 per pair; entry ``reach + m``: ``m / (U fs)`` s."""
        if self._table is None:
            n = UPSAMPLE * self.n_fft
            spectrum = np.zeros((len(self.power), n // 2 + 1), dtype=complex)
            spectrum[:, self.bins] = self.power / self.n_packets
            # irfft's sample m is (2 / n) Re sum_k Z_k exp(j 2 pi k m / n) for the bins used (none is DC)
            full = scipy.fft.irfft(spectrum, n=n, axis=1) * (n / 2.0)
            r = self.reach
            self._table = np.concatenate([full[:, n - r:], full[:, :r + 1]], axis=1).astype(np.float32)
        return self._table

    def estimates(self, pts, speed_of_sound, sample_rate):
        """``r_a r_b`` times each pair's cross-covariance at the direct delay of ``pts`` (n, 3): (n, p)."""
        d_a = np.linalg.norm(pts[:, None, :] - self.pos_a[None], axis=2)
        d_b = np.linalg.norm(pts[:, None, :] - self.pos_b[None], axis=2)
        table = self.table()
        m = (d_b - d_a) / speed_of_sound * (UPSAMPLE * sample_rate) + self.reach
        np.clip(m, 0.0, 2 * self.reach - 1e-9, out=m)
        lo = np.floor(m)
        frac = m - lo
        i = lo.astype(np.intp)
        rows = np.arange(len(table))[None, :]
        value = (1.0 - frac) * table[rows, i] + frac * table[rows, i + 1]
        return value * d_a * d_b


class SourceLevels:
    """
    Summed cross-power spectra per microphone geometry, and the level of a source at given points.

    Parameters
    ----------
    sample_rate : float
        Hz of the packets.
    speed_of_sound : float
        m/s (``levels`` may be given another).
    max_geometries : int
        Geometries kept (oldest dropped), as the floor-reflection store: about ``max_geometries * n_pairs *
        n_used`` complex values, and a table of ``UPSAMPLE * n_fft`` values per pair once read.

    """

    def __init__(self, sample_rate, speed_of_sound=343.0, max_geometries=64):
        self.sample_rate = float(sample_rate)
        self.speed_of_sound = float(speed_of_sound)
        if not self.sample_rate > 0 or not self.speed_of_sound > 0:
            raise ValueError(f'sample_rate and speed_of_sound must be positive, got {sample_rate}, '
                             f'{speed_of_sound}')
        self.max_geometries = int(max_geometries)
        if self.max_geometries < 1:
            raise ValueError(f'max_geometries must be >= 1, got {max_geometries}')
        self._geometries = deque(maxlen=self.max_geometries)

    @property
    def n_geometries(self):
        """Geometries currently stored."""
        return len(self._geometries)

    def reset(self):
        """Forget every stored spectrum."""
        self._geometries.clear()

    def add(self, lookups, cross_power):
        """
        Add one packet: ``lookups`` (each with ``pos_a``, ``pos_b`` (3,) m), ``cross_power`` of its pairs.

        ``cross_power`` is ``SpatialLikelihood.last_cross_power``: ``(bins (n_used,) int, n_fft, power
        (n_pairs, n_used) complex)``, the pairs in the order of ``lookups``. A packet of the last
        geometry's pairs at the same positions is summed into it.
        """
        bins, n_fft, power = cross_power
        if not len(lookups):
            return
        power = np.asarray(power)
        if power.shape != (len(lookups), len(bins)):
            raise ValueError(f'cross-power of shape {power.shape} for {len(lookups)} pairs and {len(bins)} '
                             'bins')
        pos_a = np.array([lk.pos_a for lk in lookups], dtype=float)
        pos_b = np.array([lk.pos_b for lk in lookups], dtype=float)
        last = self._geometries[-1] if self._geometries else None
        if last is not None and last.same_as(pos_a, pos_b, bins, int(n_fft)):
            last.add(power)
            return
        self._geometries.append(_Geometry(pos_a, pos_b, np.array(bins, dtype=np.intp), int(n_fft), power,
                                          self.sample_rate, self.speed_of_sound))

    def levels(self, points, speed_of_sound: Optional[float] = None) -> np.ndarray:
        """
        Level (n,) of a source at each of ``points`` (n, 3) m: mean square at 1 m, full scale 1.

        The median over every stored (geometry, pair) of ``r_a r_b`` times the pair's cross-covariance at
        the point's direct-path delay (module docstring), at ``speed_of_sound`` m/s (None: the store's).
        NaN when nothing is stored.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if not self._geometries or not len(pts):
            return np.full(len(pts), np.nan)
        c = self.speed_of_sound if speed_of_sound is None else float(speed_of_sound)
        values = np.concatenate([g.estimates(pts, c, self.sample_rate) for g in self._geometries], axis=1)
        return np.median(values, axis=1)


def level_db(level) -> float:
    """``10 log10(level)``, dB re full scale at 1 m; NaN when the level is NaN or not positive."""
    level = float(level)
    return 10.0 * np.log10(level) if level > 0.0 else float('nan')


def rank_by_level(entries: Sequence, levels, n_lead: int, n_found: int, lead: float) -> List:
    """
    ``entries`` in rank order with the loudest further source first when it is ``lead`` times the first.

    ``entries``: ``explaining_away.explain_away``'s list (the first's ambiguity set of ``n_lead`` entries,
    then ``n_found`` further sources, then the others); ``levels`` (len(entries),) theirs
    (``SourceLevels.levels``). The further source of largest level is put first when its level is at least
    ``lead`` times the first entry's (or the first's is not positive and its own is); the others keep their
    order. ``lead`` 0 keeps the order.
    """
    entries = list(entries)
    levels = np.asarray(levels, dtype=float)
    if len(levels) != len(entries):
        raise ValueError(f'{len(levels)} levels for {len(entries)} entries')
    further = range(n_lead, min(n_lead + n_found, len(entries)))
    if lead <= 0.0 or not len(further) or not entries:
        return entries
    k = max(further, key=lambda i: levels[i] if np.isfinite(levels[i]) else -np.inf)
    first = levels[0]
    louder = levels[k] > 0.0 and (not first > 0.0 or levels[k] >= lead * first)
    if not louder:
        return entries
    return [entries[k]] + entries[:k] + entries[k + 1:]
