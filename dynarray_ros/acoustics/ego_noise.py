# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The robot's own noise (fan, motors) on pairs of its microphones, and the notch that keeps it out.

Why: an ego-noise source is fixed in the robot's base frame, like the robot's microphones, so on a pair
of robot microphones its time difference of arrival is one constant, wherever the robot is and however
it turns: ``tau_e = (|e - b| - |e - a|) / c`` for the source at ``e`` and the microphones at ``a``,
``b`` (base frame).  Its floor image (``e`` mirrored across the base frame's ``z = 0`` plane, the floor
under a ground robot) is fixed in that frame too and has its own constant delay.  Every packet's
GCC-PHAT of such a pair then carries a peak at ``tau_e`` that says nothing about the sound source, and
the spatial likelihood credits every cell whose delay is ``tau_e``: for a source equidistant from the
two microphones (the usual fan behind the pair) the plane square to the pair through the robot.  With
two headings at a stop the two planes meet in the vertical line through the stop, where the ego-noise's
evidence adds up packet after packet and beats a distant source (``docs/evaluation.md``).

The notch: on a pair of robot microphones, the table entries within ``half_width`` of a known
ego-noise delay are set to the table's median, its background, so that the cells of those delays
gain and lose nothing from the pair (the evidence grid maps a packet's background to probability 0.5).
A source whose delay falls into the notch is not seen by that pair at that heading; the same source is
seen again after the robot turns or moves.  Pairs with a wireless microphone are left alone: there
the ego-noise's delay changes as the robot moves, and its evidence does not pile up in one place.

Audibility (optional, ``audible_share`` > 0; the likelihood's ``ego_audible``, 0 by default): the notch
applies only while the ego-noise is heard.  A table's prominence at the ego-noise delays is its largest
entry in the notch above its median, over its largest entry anywhere above its median (1: the table
peaks in the notch; near 0: nothing stands out there).  Each pair keeps the mean of it over its packets
so far, exponential over the last ``memory`` packets once it has seen that many, and its table is notched
while that mean is at least ``audible_share``.  Whatever the share, the mean is kept and reported
(``report``: the fusion's ``ego-noise`` diagnostic), so a robot can see whether its fan is heard.  Why it
is off by default: a running fan puts the pair's peak at its delay packet after packet, but a source near
the pair's broadside at most stops does too.  Per-scene means (``bench/accuracy.py``'s scenes, robot
microphones alone): with the simulated fan 0.60-0.98 at fixed stops and 0.69-0.96 turning at each stop
(seeds 0-19); without a fan 0.34-0.49 in our rooms (seeds 0-4, turning) and 0.23-0.73 in
pyroomacoustics' (seeds 0-19, fixed stops).  ``docs/evaluation.md`` compares the accuracy with a share of
0.65.
"""

from dataclasses import dataclass
from typing import Dict, List, Mapping, Sequence, Tuple

import numpy as np

from dynarray_ros.core.median import median

#: packets over which a pair's ego-noise prominence is averaged: about four stops of ten packets, so a
#: source lying at the ego-noise delay through one stop does not switch the notch on
DEFAULT_MEMORY = 40.0


def _positions(points, what):
    """``points`` as a finite float array (k, 3) m, or ValueError naming ``what``."""
    arr = np.asarray(points, dtype=float)
    if arr.size == 0:
        return np.zeros((0, 3))
    arr = arr.reshape(-1, 3) if arr.ndim == 1 and arr.size == 3 else arr
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f'{what} must be finite base-frame positions (k, 3) m, got shape {np.shape(points)}')
    return arr


@dataclass(frozen=True)
class EgoNoise:
    """
    Where the robot's ego-noise sources and microphones are in its base frame (z = 0: the floor).

    Attributes
    ----------
    robot_microphones : mapping
        ``{microphone id: (3,) base-frame position m}`` of the microphones mounted on the robot.
    sources : ndarray (k, 3)
        Base-frame positions of the ego-noise sources, m (k = 0: none).

    """

    robot_microphones: Mapping[str, Tuple[float, float, float]]
    sources: np.ndarray

    def __post_init__(self):
        mics = {str(k): tuple(float(v) for v in _positions(p, f'robot microphone {k!r}')[0])
                for k, p in dict(self.robot_microphones).items()}
        object.__setattr__(self, 'robot_microphones', mics)
        object.__setattr__(self, 'sources', _positions(self.sources, 'ego-noise sources'))

    def lags(self, speed_of_sound) -> Dict[Tuple[str, str], np.ndarray]:
        """
        Delays (s) of every source and its floor image on every pair of robot microphones.

        Returns ``{(id_a, id_b): (m,) s}`` with ``id_a < id_b`` and the delay ``t_b - t_a`` (the
        orientation of ``SpatialLikelihood``'s tables), distinct delays only (within 1 ns); empty without
        sources or with fewer than two robot microphones.
        """
        c = float(speed_of_sound)
        if not (np.isfinite(c) and c > 0):
            raise ValueError(f'speed_of_sound must be positive, got {speed_of_sound}')
        if self.sources.shape[0] == 0:
            return {}
        emitters = np.vstack([self.sources, self.sources * np.array([1.0, 1.0, -1.0])])
        ids = sorted(self.robot_microphones)
        out = {}
        for i, id_a in enumerate(ids):
            for id_b in ids[i + 1:]:
                a = np.array(self.robot_microphones[id_a])
                b = np.array(self.robot_microphones[id_b])
                tau = (np.linalg.norm(emitters - b, axis=1) - np.linalg.norm(emitters - a, axis=1)) / c
                out[(id_a, id_b)] = np.unique(np.round(tau, 9))
        return out


class EgoNoiseNotch:
    """
    The notch of known ego-noise delays in the level-0 tables of robot-microphone pairs (module docstring).

    Parameters
    ----------
    lags : mapping
        ``{(id_a, id_b): delays s}`` (``EgoNoise.lags``), either id order (the delays are of ``t_b - t_a``
        for the order given).
    half_width : float
        Half width of each notch, s (> 0).
    audible_share : float
        The pair's table is notched while its mean prominence at the ego-noise delays is at least this
        (module docstring; 0: in every packet), in [0, 1].
    memory : float
        Packets over which the prominence is averaged (>= 1): a plain mean of the first ``memory``
        packets, then exponential.

    Attributes
    ----------
    prominence : dict
        ``{(id_a, id_b): mean prominence}`` of the pairs seen so far.
    n_notched, n_inaudible : int
        Tables notched, and tables left alone because their pair's ego-noise was not heard.

    """

    def __init__(self, lags: Mapping[Tuple[str, str], Sequence[float]], half_width, audible_share=0.0,
                 memory=DEFAULT_MEMORY):
        self.half_width = float(half_width)
        if not (np.isfinite(self.half_width) and self.half_width > 0):
            raise ValueError(f'half_width must be a positive number of seconds, got {half_width}')
        self.audible_share, self.memory = float(audible_share), float(memory)
        if not 0.0 <= self.audible_share <= 1.0:
            raise ValueError(f'audible_share must be in [0, 1], got {audible_share}')
        if not (np.isfinite(self.memory) and self.memory >= 1.0):
            raise ValueError(f'memory must be a number of packets >= 1, got {memory}')
        self.lags = {}
        for (ia, ib), taus in dict(lags).items():
            taus = np.asarray(taus, dtype=float).ravel()
            if not np.all(np.isfinite(taus)):
                raise ValueError(f'ego-noise delays of ({ia}, {ib}) must be finite, got {taus}')
            key, sign = ((str(ia), str(ib)), 1.0) if str(ia) < str(ib) else ((str(ib), str(ia)), -1.0)
            self.lags[key] = sign * taus
        self.prominence = {}
        self._packets = {}
        self.n_notched = 0
        self.n_inaudible = 0

    def rows(self, keys) -> List[Tuple[int, Tuple[str, str], np.ndarray]]:
        """``(pair index, key, delays s)`` of the pairs among ``keys`` (oriented id pairs) with a notch."""
        return [(p, k, self.lags[k]) for p, k in enumerate(keys) if k in self.lags]

    def slices(self, taus, max_delay, n_table) -> List[slice]:
        """Table entries within ``half_width`` of each of ``taus`` (s) on a table over +-``max_delay`` s."""
        dt = 2.0 * float(max_delay) / (int(n_table) - 1)
        out = []
        for tau in taus:
            lo = int(np.ceil((tau - self.half_width + max_delay) / dt - 1e-9))
            hi = int(np.floor((tau + self.half_width + max_delay) / dt + 1e-9))
            lo, hi = max(lo, 0), min(hi, int(n_table) - 1)
            if hi >= lo:
                out.append(slice(lo, hi + 1))
        return out

    def apply(self, tables, layouts, rows):
        """
        Notch ``tables`` in place, each notched entry set to its table's median (before the notch).

        ``tables``: list of (n_table_p,) level-0 tables; ``layouts``: one ``(max_delay s, n_table)`` per
        table; ``rows``: from ``rows``.  A pair whose ego-noise is not heard (``audible_share``) is left
        as it is.
        """
        for p, key, taus in rows:
            table = tables[p]
            max_delay, n_table = layouts[p]
            spans = self.slices(taus, max_delay, n_table)
            if not spans:
                continue
            background = median(table)
            if not self._heard(key, prominence(table, spans, background)):
                self.n_inaudible += 1
                continue
            for s in spans:
                table[s] = background
            self.n_notched += 1

    def report(self) -> str:
        """Each pair's mean prominence and whether it is heard, for diagnostics (one line)."""
        if not self.prominence:
            return 'not measured yet (no packet of robot pairs alone)'
        state = {True: 'notched', False: 'not heard, not notched'}
        return ', '.join(f'{a}-{b} {m:.2f} {state[m >= self.audible_share]}'
                         for (a, b), m in sorted(self.prominence.items()))

    def _heard(self, key, value):
        """Update the pair's mean prominence with this packet's ``value``; whether its notch applies."""
        mean, n = self.prominence.get(key, 0.0), self._packets.get(key, 0) + 1
        # the plain mean of the first ``memory`` packets, then exponential: one packet at the start
        # weighs no more than any other
        mean += (value - mean) / min(n, self.memory)
        self.prominence[key], self._packets[key] = mean, n
        return mean >= self.audible_share


def prominence(table, spans, background) -> float:
    """
    Return the table's peak in ``spans`` over its peak anywhere, both above ``background``.

    ``table`` (n,) float; ``spans``: slices of it; ``background``: its median.  In [0, 1]; 0 for a table
    with nothing above its background.
    """
    top = float(np.max(table)) - background
    if not top > 0.0:
        return 0.0
    inside = max(float(np.max(table[s])) for s in spans) - background
    return min(max(inside / top, 0.0), 1.0)
