# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Exact fractional delays: Kaiser-windowed sinc interpolation, a fast tabulated form, and delay-and-sum.

Every propagation path of the simulator (direct sound, image source, plane wave) is one windowed-sinc
interpolator centred on its arrival time, so delays are not rounded to samples.
"""

import functools
import math

import numpy as np

# half-length of the windowed-sinc fractional-delay interpolator, samples
SINC_HALF_WIDTH = 16
_KAISER_BETA = 8.0


def fractional_delay_taps(fractions):
    """
    Windowed-sinc interpolation taps for delays of ``n + fraction`` samples.

    Parameters
    ----------
    fractions : array_like, shape (k,)
        Fractional parts of the delays, in samples, in [0, 1).

    Returns
    -------
    taps : ndarray, shape (k, 2 * SINC_HALF_WIDTH)
        ``taps[i, j]`` is the weight of output sample ``n_i + j - SINC_HALF_WIDTH + 1`` for an impulse
        arriving at ``n_i + fractions[i]`` samples.

    """
    w = SINC_HALF_WIDTH
    f = np.asarray(fractions, dtype=float).reshape(-1, 1)
    x = np.arange(-w + 1, w + 1, dtype=float)[None, :] - f
    arg = np.clip(1.0 - (x / w) ** 2, 0.0, None)
    window = np.i0(_KAISER_BETA * np.sqrt(arg)) / np.i0(_KAISER_BETA)
    return np.sinc(x) * window


def _kaiser_series(v, derivative=False, n_terms=40):
    """I0(beta sqrt(v)) (or its derivative in v) as its power series, valid (analytic) for any real v."""
    q = (_KAISER_BETA ** 2 / 4.0) * np.asarray(v, float)
    if derivative:
        c = [k / math.factorial(k) ** 2 for k in range(1, n_terms)]
    else:
        c = [1.0 / math.factorial(k) ** 2 for k in range(n_terms)]
    acc = np.full_like(q, c[-1])
    for ck in c[-2::-1]:
        acc = acc * q + ck
    return acc * (_KAISER_BETA ** 2 / 4.0) if derivative else acc


class TapTable:
    """
    Fast `fractional_delay_taps`: cubic Hermite interpolation in the fraction of tabulated taps and slopes.

    The taps are analytic in the fraction, so with ``n`` = 1024 table steps the interpolation error is
    below 1e-13 (checked against the direct formula in test/simulation/test_acoustic_fast_path.py);
    evaluating it costs about an eighth of the direct Bessel-function formula.
    """

    def __init__(self, n=1024):
        w = SINC_HALF_WIDTH
        self.n = int(n)
        f = np.arange(self.n + 1) / self.n
        x = np.arange(-w + 1, w + 1, dtype=float)[None, :] - f[:, None]
        v = 1.0 - (x / w) ** 2
        i0b = float(np.i0(_KAISER_BETA))
        sx = np.sinc(x)
        g = _kaiser_series(v)
        with np.errstate(invalid='ignore', divide='ignore'):
            dsinc = np.where(np.abs(x) < 1e-12, 0.0, (np.cos(np.pi * x) - sx) / x)
        d_dx = (dsinc * g + sx * _kaiser_series(v, derivative=True) * (-2.0 * x / w ** 2)) / i0b
        self.taps = sx * g / i0b
        self.slopes = -d_dx / self.n   # d taps / d (table step) = -d taps / dx / n

    def __call__(self, fractions):
        s = np.asarray(fractions, float).reshape(-1) * self.n
        i = np.clip(s.astype(np.int64), 0, self.n - 1)
        t = (s - i)[:, None]
        t2 = t * t
        t3 = t2 * t
        return ((2 * t3 - 3 * t2 + 1) * self.taps[i] + (t3 - 2 * t2 + t) * self.slopes[i]
                + (3 * t2 - 2 * t3) * self.taps[i + 1] + (t3 - t2) * self.slopes[i + 1])


@functools.lru_cache(maxsize=1)
def _shared_tap_table():
    return TapTable()


def fast_taps(fractions):
    """`fractional_delay_taps` through the shared `TapTable` (built on first use, about 10 ms)."""
    return _shared_tap_table()(fractions)


def delay_and_sum(signals, starts, taps, n):
    """
    Sum of fractionally delayed rows, ``sum_k convolve(signals[k, s_k:s_k + n + 2w - 1], taps[k], 'valid')``.

    Parameters
    ----------
    signals : ndarray, shape (k, m)
    starts : ndarray of int, shape (k,)
        First sample ``s_k`` of each row's segment.
    taps : ndarray, shape (k, 2 * SINC_HALF_WIDTH)
    n : int
        Output samples.

    Returns
    -------
    out : ndarray, shape (n,)
        Computed as one matrix product ``P = taps[:, ::-1].T @ seg`` of the gathered segments, then
        ``out[t] = sum_i P[i, t + i]`` (the same sum, reordered; equal to rounding).

    """
    n_taps = taps.shape[1]
    m = n + n_taps - 1
    seg = np.empty((len(starts), m))
    for k, s in enumerate(np.asarray(starts, np.int64)):
        seg[k] = signals[k, s:s + m]
    prod = np.ascontiguousarray(taps[:, ::-1].T) @ seg           # (n_taps, m), C order
    # element (i, t + i) sits at flat index m * i + t + i
    diag = np.lib.stride_tricks.as_strided(prod, shape=(n, n_taps),
                                           strides=(prod.strides[1], prod.strides[0] + prod.strides[1]),
                                           writeable=False)
    return diag.sum(axis=1)
