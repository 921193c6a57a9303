# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Per-channel latency from a recording of a source at a known position (e.g. a loudspeaker on the robot).

With the source at ``s`` and microphones at known positions, a channel ``m`` hears the sound
``(|s - m| - |s - r|) / c`` seconds after the reference channel ``r`` (geometry), plus the difference of
their latencies.  Per packet the GCC-PHAT delay of ``(r, m)`` is the peak of the exact energy on a delay
table over ``+-(|m - r| / c + max_latency)`` (``gcc_phat.gcc_phat_pairs``), refined to a fraction of a
table step by a parabola through the peak and its neighbours; the latency of ``m`` is that delay minus
the geometric one plus the reference's own latency.  The median over packets is the estimate (robust to
packets where a reflection or a pause wins), the spread is the scaled median absolute deviation.
Packets whose peak energy is below ``MIN_PEAK_ENERGY`` (silence, no coherent sound) are left out.
"""

from dataclasses import dataclass
from typing import Dict, Mapping, Optional

import numpy as np

from dynarray_ros.acoustics.gcc_phat import gcc_phat_pairs

#: GCC-PHAT peak energy below which a packet carries no usable delay (energies of incoherent noise
#: stay around 0.02-0.05 at 1024+ bins; a clear direct sound gives 0.2 and more)
MIN_PEAK_ENERGY = 0.1
#: delay-table entries per sample period: the parabola through a peak this finely sampled is exact to
#: far below 0.01 samples
TABLE_OVERSAMPLING = 8
#: median absolute deviation -> standard deviation of a normal distribution
MAD_TO_SIGMA = 1.4826
#: default search range beyond the geometric delay, s (digital wireless receivers: a few ms)
DEFAULT_MAX_LATENCY_S = 0.02


@dataclass(frozen=True)
class LatencyEstimate:
    """
    The latency of one channel.

    Attributes
    ----------
    name : str
        Microphone name.
    latency : float
        Median latency over the packets used, s (relative to the reference's stated latency).
    spread : float
        Scaled median absolute deviation over those packets, s (nan with fewer than 2 packets).
    n_packets : int
        Packets with a usable GCC-PHAT peak.

    """

    name: str
    latency: float
    spread: float
    n_packets: int


def packet_delays(frames, sample_rate, reference, max_delays):
    """
    GCC-PHAT delay (n_channels,) s of each row of ``frames`` (n_channels, n_samples) behind row ``reference``.

    ``max_delays`` (n_channels,) s: each row's search half-range.  The reference's own entry is 0; a row
    whose peak energy is below ``MIN_PEAK_ENERGY`` gets nan.
    """
    frames = np.asarray(frames, dtype=float)
    n = frames.shape[0]
    others = [m for m in range(n) if m != reference]
    out = np.full(n, np.nan)
    out[reference] = 0.0
    if not others:
        return out
    max_delays = np.asarray(max_delays, dtype=float)[others]
    n_delays = int(np.ceil(2.0 * max_delays.max() * sample_rate * TABLE_OVERSAMPLING)) + 1
    pairs = np.array([(reference, m) for m in others])
    energies, delays = gcc_phat_pairs(frames, sample_rate, pairs, max_delays, n_delays=n_delays)
    for p, m in enumerate(others):
        e = energies[p]
        k = int(np.argmax(e))
        if e[k] < MIN_PEAK_ENERGY:
            continue
        out[m] = delays[p, k] + _parabola_offset(e, k) * (delays[p, 1] - delays[p, 0])
    return out


def _parabola_offset(e, k):
    """Offset (table steps, in [-0.5, 0.5]) of the vertex of the parabola through ``e[k-1:k+2]``."""
    if k == 0 or k == e.size - 1:
        return 0.0
    denom = e[k - 1] - 2.0 * e[k] + e[k + 1]
    if denom >= 0:
        return 0.0
    return float(np.clip(0.5 * (e[k - 1] - e[k + 1]) / denom, -0.5, 0.5))


def estimate_latencies(recording, sample_rate, names, positions, source, reference, speed_of_sound,
                       packet_samples, max_latency=DEFAULT_MAX_LATENCY_S,
                       known_latencies: Optional[Mapping[str, float]] = None) -> Dict[str, LatencyEstimate]:
    """
    Latency of every channel of ``recording`` against the ``reference`` channel.

    Parameters
    ----------
    recording : ndarray (n_channels, n_samples)
        The recording, one row per microphone of ``names``.
    sample_rate : float
        Hz.
    names : list[str]
        Microphone name of each row.
    positions : ndarray (n_channels, 3)
        Microphone positions, m, in the same frame as ``source``.
    source : ndarray (3,)
        Source position, m.
    reference : str
        Name of the reference row (a channel whose latency is known, normally 0).
    speed_of_sound : float
        m/s.
    packet_samples : int
        Samples per analysed packet.
    max_latency : float
        Largest latency difference searched, s.
    known_latencies : mapping or None
        ``{name: s}`` latencies already known (the reference's is added to every estimate).

    Returns ``{name: LatencyEstimate}`` for every row but the reference.  Raises ``ValueError`` for
    inconsistent input or a recording shorter than one packet.

    """
    x = np.asarray(recording, dtype=float)
    names = [str(n) for n in names]
    positions = np.asarray(positions, dtype=float)
    source = np.asarray(source, dtype=float).reshape(3)
    if x.ndim != 2 or x.shape[0] != len(names) or positions.shape != (len(names), 3):
        raise ValueError(f'recording {x.shape} and positions {positions.shape} do not match '
                         f'{len(names)} names')
    if reference not in names:
        raise ValueError(f'reference {reference!r} is not one of {names}')
    n = int(packet_samples)
    if n < 2 or x.shape[1] < n:
        raise ValueError(f'the recording has {x.shape[1]} samples, fewer than one packet of {n}')
    if not max_latency > 0:
        raise ValueError(f'max_latency must be positive, got {max_latency} s')
    r = names.index(reference)
    dist = np.linalg.norm(positions - source, axis=1)
    geometric = (dist - dist[r]) / float(speed_of_sound)
    max_delays = np.linalg.norm(positions - positions[r], axis=1) / float(speed_of_sound) + max_latency
    per_packet = np.array([packet_delays(x[:, s:s + n], sample_rate, r, max_delays)
                           for s in range(0, x.shape[1] - n + 1, n)])
    offset = float(dict(known_latencies or {}).get(reference, 0.0))
    out = {}
    for m, name in enumerate(names):
        if m == r:
            continue
        values = per_packet[:, m][np.isfinite(per_packet[:, m])] - geometric[m] + offset
        if values.size == 0:
            out[name] = LatencyEstimate(name, float('nan'), float('nan'), 0)
            continue
        median = float(np.median(values))
        spread = MAD_TO_SIGMA * float(np.median(np.abs(values - median))) if values.size > 1 else float('nan')
        out[name] = LatencyEstimate(name, median, spread, int(values.size))
    return out
