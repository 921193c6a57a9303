# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Noise signals: reproducible random-access white noise, spectrally shaped noise, and diffuse directions.

Every noise component of the simulator is drawn in blocks from generators seeded by the block number,
so any range of samples can be rendered without generating what lies before it.
"""

import hashlib
import math

import numpy as np
from scipy import signal as sps


def as_generator(rng):
    """``rng`` as a ``numpy.random.Generator`` (an int or None seeds a new one)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise TypeError('rng must be a numpy.random.Generator or an int seed, got %r' % type(rng).__name__)


def seed_from(*parts):
    """Map arbitrary hashable parts (ints, strings, float arrays) to a non-negative 64-bit seed."""
    h = hashlib.blake2b(digest_size=8)
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b'|')
    return int.from_bytes(h.digest(), 'little')


def _fir_from_gains(freqs_hz, gains, sample_rate, n_taps=1025):
    """Linear-phase FIR with the given magnitude response, normalised to unit white-noise power gain."""
    nyq = sample_rate / 2.0
    f = np.concatenate(([0.0], np.clip(np.asarray(freqs_hz, float), 1e-3, nyq * 0.999) / nyq, [1.0]))
    g = np.concatenate(([gains[0]], gains, [gains[-1]]))
    order = np.argsort(f, kind='stable')
    f, g = f[order], g[order]
    f, idx = np.unique(f, return_index=True)
    g = g[idx]
    h = sps.firwin2(n_taps, f, g)
    return h / np.sqrt(np.sum(h ** 2))


def spectrum_filter(kind, sample_rate, n_taps=1025):
    """
    FIR filter shaping unit white noise into a noise of the given spectrum.

    Parameters
    ----------
    kind : {'white', 'pink', 'brown', 'ventilation', 'ego'}
        'pink' falls 3 dB/octave above 50 Hz, 'brown' 6 dB/octave, 'ventilation' is pink with extra low
        rumble below 300 Hz, 'ego' is a robot's fan/motor spectrum (low rumble and a 1-2 kHz whine).
    sample_rate : float
        Hz.
    n_taps : int
        Length of the linear-phase FIR (odd).

    Returns
    -------
    taps : ndarray, shape (n_taps,)
        Normalised so that filtering unit-variance white noise gives unit variance (1 for 'white').

    """
    if kind == 'white':
        return np.ones(1)
    f = np.geomspace(20.0, sample_rate / 2.0, 64)
    if kind == 'pink':
        g = 1.0 / np.sqrt(np.maximum(f, 50.0))
    elif kind == 'brown':
        g = 1.0 / np.maximum(f, 50.0)
    elif kind == 'ventilation':
        g = 1.0 / np.sqrt(np.maximum(f, 40.0)) * (1.0 + 2.0 / (1.0 + (f / 300.0) ** 2))
    elif kind == 'ego':
        g = 1.0 / np.maximum(f, 80.0) + 0.004 * np.exp(-0.5 * (np.log2(f / 1400.0) / 0.35) ** 2)
    else:
        raise ValueError("unknown noise spectrum %r; expected 'white', 'pink', 'brown', 'ventilation' or "
                         "'ego'" % (kind,))
    return _fir_from_gains(f, g, sample_rate, n_taps)


class BlockNoise:
    """
    Unit-variance white noise on all integer sample times, addressable at random.

    Block ``b`` of every channel is drawn from a generator seeded by ``(seed, b)``, so any range of samples
    is reproducible without generating what lies before it.
    """

    def __init__(self, seed, n_channels, block=8192, cache_blocks=8):
        self.seed = int(seed)
        self.n_channels = int(n_channels)
        self.block = int(block)
        self._cache = {}
        self._cache_blocks = cache_blocks

    def _block(self, b):
        got = self._cache.get(b)
        if got is None:
            rng = np.random.default_rng([self.seed & 0xFFFFFFFFFFFF, b + (1 << 40)])
            got = rng.standard_normal((self.n_channels, self.block))
            if len(self._cache) >= self._cache_blocks:
                self._cache.pop(next(iter(self._cache)))
            self._cache[b] = got
        return got

    def segment(self, start, n):
        """Return samples ``[start, start + n)`` of every channel, shape (n_channels, n)."""
        start = int(start)
        n = int(n)
        b0 = start // self.block
        b1 = (start + n - 1) // self.block if n > 0 else b0
        parts = [self._block(b) for b in range(b0, b1 + 1)]
        cat = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        off = start - b0 * self.block
        return cat[:, off:off + n]


class ShapedNoise:
    """Random-access single-channel noise: block white noise through a spectral FIR, plus optional tones."""

    def __init__(self, seed, taps, sample_rate, tones=()):
        self._white = BlockNoise(seed, 1)
        self._taps = np.asarray(taps, float)
        self._fs = float(sample_rate)
        self._tones = list(tones)  # (frequency Hz, amplitude, phase rad)
        noise_power = 1.0 - sum(0.5 * a * a for _, a, _ in self._tones)
        if noise_power <= 0:
            raise ValueError('tone amplitudes leave no power for the noise part')
        self._noise_gain = math.sqrt(noise_power)

    def segment(self, start, n):
        lt = len(self._taps)
        w = self._white.segment(start - lt + 1, n + lt - 1)[0]
        out = self._noise_gain * (sps.fftconvolve(w, self._taps, mode='valid') if lt > 1 else w)
        if self._tones:
            t = np.arange(start, start + n) / self._fs
            for f, a, ph in self._tones:
                out = out + a * np.sin(2 * np.pi * f * t + ph)
        return out


def fibonacci_sphere(n):
    """Quasi-uniform unit vectors on the sphere, shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
