# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Acoustic simulator: source signals, shoebox-room propagation, diffuse ambient and robot ego-noise.

Everything is deterministic given its seeds and can be rendered in arbitrary consecutive pieces: rendering
samples ``[a, b)`` and then ``[b, c)`` gives the same samples as rendering ``[a, c)`` at once, for a fixed
geometry. That is what lets a ROS node stream packets from it.

Levels are in dB relative to the mean square of the source signal, i.e. 0 dB is the power of the direct
sound 1 m from the source in free field (the source signal is the pressure at 1 m; amplitude falls as 1/r).

Propagation uses exact fractional delays: every path (direct sound, image source, plane wave) is a
Kaiser-windowed sinc interpolator centred on its arrival time, so delays are not rounded to samples.

Diffuse ambient noise is modelled as many mutually uncorrelated plane waves arriving from quasi-uniformly
spread directions (a Fibonacci sphere). Between two microphones a distance ``d`` apart this gives the
spherically isotropic coherence ``sin(k d) / (k d)``, ``k = 2 pi f / c``, for any microphone positions,
also when microphones move between packets, which a frequency-domain coherence mixing model cannot offer.
"""

from dataclasses import dataclass
import functools
import hashlib
import math

import numpy as np
from scipy import fft as sp_fft
from scipy import signal as sps

SIGNAL_KINDS = ('speech', 'music', 'radio', 'noise', 'white', 'pink')

# half-length of the windowed-sinc fractional-delay interpolator, samples
SINC_HALF_WIDTH = 16
_KAISER_BETA = 8.0
_MIN_DISTANCE = 0.01  # m; closer paths are clamped to keep 1/r finite
HIGHPASS_HZ = 40.0    # corner of the high-pass applied to every room impulse response


# ----------------------------------------------------------------------------------------------------------
# small numeric helpers


def _check_rng(rng):
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise TypeError('rng must be a numpy.random.Generator or an int seed, got %r' % type(rng).__name__)


def _seed_from(*parts):
    """Map arbitrary hashable parts (ints, strings, float arrays) to a non-negative 64-bit seed."""
    h = hashlib.blake2b(digest_size=8)
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p, dtype=np.float64).tobytes())
        else:
            h.update(repr(p).encode())
        h.update(b'|')
    return int.from_bytes(h.digest(), 'little')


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


class _TapTable:
    """
    Fast `fractional_delay_taps`: cubic Hermite interpolation in the fraction of tabulated taps and slopes.

    The taps are analytic in the fraction, so with ``n`` = 1024 table steps the interpolation error is
    below 1e-13 (checked against the direct formula in test/test_acoustic_fast_path.py); evaluating it
    costs about an eighth of the direct Bessel-function formula.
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


_TAP_TABLE = None


def _fast_taps(fractions):
    """`fractional_delay_taps` through the shared `_TapTable` (built on first use, about 10 ms)."""
    global _TAP_TABLE
    if _TAP_TABLE is None:
        _TAP_TABLE = _TapTable()
    return _TAP_TABLE(fractions)


def _delay_and_sum(signals, starts, taps, n):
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


class _BlockNoise:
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


class _ShapedNoise:
    """Random-access single-channel noise: block white noise through a spectral FIR, plus optional tones."""

    def __init__(self, seed, taps, sample_rate, tones=()):
        self._white = _BlockNoise(seed, 1)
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


# ----------------------------------------------------------------------------------------------------------
# source signals


def _normalise(x):
    rms = np.sqrt(np.mean(x ** 2))
    return x / rms if rms > 0 else x


def _resonator(f, bw, fs):
    """Second-order all-pole resonance at f Hz with bandwidth bw Hz: (b, a) with unit gain at f."""
    r = math.exp(-math.pi * bw / fs)
    theta = 2 * math.pi * f / fs
    a = np.array([1.0, -2 * r * math.cos(theta), r * r])
    z = np.exp(1j * theta)
    gain = abs(a[0] + a[1] / z + a[2] / z ** 2)
    return np.array([gain]), a


_VOWELS = np.array([  # F1, F2, F3 in Hz (adult average)
    [730, 1090, 2440], [270, 2290, 3010], [300, 870, 2240], [530, 1840, 2480],
    [660, 1720, 2410], [570, 840, 2410], [440, 1020, 2240], [490, 1350, 1690], [640, 1190, 2390]])


def _speech(n, fs, rng):
    out = np.zeros(n)
    f0_speaker = rng.uniform(95.0, 210.0)
    t = int(rng.uniform(0.0, 0.3) * fs)
    while t < n:
        # a phrase of syllables, words separated by short gaps, phrases by pauses
        n_syll = int(rng.integers(3, 10))
        f0_word = f0_speaker * rng.uniform(0.9, 1.15)
        for s in range(n_syll):
            if rng.random() < 0.3:
                t += int(rng.uniform(0.01, 0.05) * fs)
            dur = 1.0 / rng.uniform(3.0, 6.0)            # syllable rate 3-6 Hz
            ns = int(dur * fs)
            if t + ns > n:
                ns = n - t
            if ns < 32:
                t = n
                break
            seg = np.zeros(ns)
            # unvoiced onset consonant (fricative / plosive burst) with some probability
            n_cons = 0
            if rng.random() < 0.55:
                n_cons = min(ns // 3, int(rng.uniform(0.03, 0.09) * fs))
                lo = rng.uniform(1800.0, 3200.0)
                b, a = sps.butter(2, [lo / (fs / 2), min(0.95, (lo + rng.uniform(1200, 2200)) / (fs / 2))],
                                  btype='band')
                burst = sps.lfilter(b, a, rng.standard_normal(n_cons))
                burst *= np.hanning(n_cons) * rng.uniform(0.2, 0.5)
                seg[:n_cons] += burst
            # voiced nucleus: glottal pulse train with a falling/rising f0 contour through formant filters
            nv = ns - n_cons
            tt = np.arange(nv) / fs
            f0 = f0_word * (1.0 + rng.uniform(-0.12, 0.12) * tt / max(dur, 1e-3)) * (1 - 0.02 * s)
            f0 *= 1.0 + 0.01 * rng.standard_normal(nv).cumsum() / np.sqrt(np.arange(1, nv + 1))
            phase = np.cumsum(f0 / fs)
            pulses = np.diff(np.floor(phase), prepend=0.0)
            b_g, a_g = np.array([1.0]), np.array([1.0, -0.97])   # glottal spectral tilt
            exc = sps.lfilter(b_g, a_g, pulses) + 0.03 * rng.standard_normal(nv)
            formants = _VOWELS[rng.integers(len(_VOWELS))] * rng.uniform(0.9, 1.12)
            voiced = np.zeros(nv)
            for k, fk in enumerate(formants):
                b, a = _resonator(min(fk, 0.45 * fs), 60.0 + 40.0 * k, fs)
                voiced += sps.lfilter(b, a, exc) * (1.0, 0.5, 0.25)[k]
            voiced = np.diff(voiced, prepend=0.0)                  # lip radiation, +6 dB/octave
            env = np.sin(np.pi * np.linspace(0.0, 1.0, nv)) ** 1.5  # syllabic amplitude modulation
            pk = np.max(np.abs(voiced)) or 1.0
            seg[n_cons:] += voiced * env / pk
            out[t:t + ns] += seg * rng.uniform(0.5, 1.0)
            t += ns
        t += int(rng.uniform(0.15, 0.6) * fs)                      # pause between phrases
    return out


def _tone(n, fs, f0, rng, n_harm=10, decay=1.2):
    tt = np.arange(n) / fs
    vib = 1.0 + 0.004 * np.sin(2 * np.pi * rng.uniform(4.0, 6.0) * tt)
    phase = 2 * np.pi * np.cumsum(f0 * vib) / fs
    x = np.zeros(n)
    for k in range(1, n_harm + 1):
        if k * f0 >= 0.45 * fs:
            break
        x += np.sin(k * phase + rng.uniform(0, 2 * np.pi)) / k ** decay
    attack = min(n, int(0.01 * fs))
    env = np.exp(-tt / rng.uniform(0.3, 0.8))
    env[:attack] *= np.linspace(0.0, 1.0, attack)
    env[-attack:] *= np.linspace(1.0, 0.0, attack)
    return x * env


def _music(n, fs, rng):
    out = np.zeros(n)
    beat = 60.0 / rng.uniform(90.0, 130.0)
    scale = np.array([0, 2, 4, 5, 7, 9, 11])
    root = int(rng.integers(55, 65))
    nb = int(beat * fs)
    t0 = 0
    i = 0
    while t0 < n:
        # melody: one or two notes per beat
        sub = int(rng.integers(1, 3))
        for s in range(sub):
            a = t0 + s * nb // sub
            m = root + scale[rng.integers(7)] + 12 * int(rng.integers(0, 2))
            ln = min(n - a, nb // sub)
            if ln > 16:
                out[a:a + ln] += 0.5 * _tone(ln, fs, 440.0 * 2 ** ((m - 69) / 12), rng)
        # bass every two beats
        if i % 2 == 0:
            m = root - 24 + scale[rng.integers(7)]
            ln = min(n - t0, 2 * nb)
            if ln > 16:
                out[t0:t0 + ln] += 0.4 * _tone(ln, fs, 440.0 * 2 ** ((m - 69) / 12), rng, n_harm=6)
        # percussion: kick on 1 and 3, snare on 2 and 4, hi-hat on every half beat
        ln = min(n - t0, int(0.25 * fs))
        tt = np.arange(ln) / fs
        if i % 2 == 0:
            f = 50.0 + 70.0 * np.exp(-tt / 0.03)
            out[t0:t0 + ln] += 0.8 * np.sin(2 * np.pi * np.cumsum(f) / fs) * np.exp(-tt / 0.12)
        else:
            b, a = sps.butter(2, [1000.0 / (fs / 2), 4500.0 / (fs / 2)], btype='band')
            out[t0:t0 + ln] += 0.6 * sps.lfilter(b, a, rng.standard_normal(ln)) * np.exp(-tt / 0.07)
        b, a = sps.butter(2, 3500.0 / (fs / 2), btype='high')
        for h in (t0, t0 + nb // 2):
            lh = min(n - h, int(0.06 * fs))
            if lh > 8:
                th = np.arange(lh) / fs
                out[h:h + lh] += 0.3 * sps.lfilter(b, a, rng.standard_normal(lh)) * np.exp(-th / 0.02)
        t0 += nb
        i += 1
    return out


def _pink(n, rng):
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.arange(len(spec), dtype=float)
    f[0] = 1.0
    return np.fft.irfft(spec / np.sqrt(f), n)


def source_signal(kind, duration_s, sample_rate, rng):
    """
    Synthesise a broadband test signal.

    Parameters
    ----------
    kind : {'speech', 'music', 'radio', 'noise', 'white', 'pink'}
        'speech': voiced syllables (glottal pulses through formant resonators, f0 90-230 Hz) with unvoiced
        onsets, syllabic amplitude modulation at 3-6 Hz, short gaps between words and pauses between
        phrases.
        'music': harmonic melody and bass tones, kick/snare/hi-hat percussion; nearly continuous.
        'radio': an FM-broadcast-like mix of music and speech, band-limited to 80-5000 Hz, with hiss.
        'noise' / 'white': white Gaussian noise; 'pink': 1/f power spectrum.
    duration_s : float
        Length in s (> 0).
    sample_rate : float
        Hz.
    rng : numpy.random.Generator or int
        Randomness; the same generator state gives the same signal.

    Returns
    -------
    x : ndarray, shape (round(duration_s * sample_rate),)
        Normalised to unit RMS.

    """
    if kind not in SIGNAL_KINDS:
        raise ValueError('unknown signal kind %r; expected one of %s' % (kind, ', '.join(SIGNAL_KINDS)))
    if not duration_s > 0 or not sample_rate > 0:
        raise ValueError('duration_s and sample_rate must be positive, got %r and %r'
                         % (duration_s, sample_rate))
    rng = _check_rng(rng)
    fs = float(sample_rate)
    n = int(round(duration_s * fs))
    if kind in ('noise', 'white'):
        x = rng.standard_normal(n)
    elif kind == 'pink':
        x = _pink(n, rng)
    elif kind == 'speech':
        x = _speech(n, fs, rng)
    elif kind == 'music':
        x = _music(n, fs, rng)
    else:
        mus = _normalise(_music(n, fs, rng))
        sp = _normalise(_speech(n, fs, rng))
        x = 0.8 * mus + 0.6 * sp
        hi = min(5000.0, 0.45 * fs)
        b, a = sps.butter(4, [80.0 / (fs / 2), hi / (fs / 2)], btype='band')
        x = sps.filtfilt(b, a, x) + 0.03 * _normalise(_pink(n, rng))
    return _normalise(x)


# ----------------------------------------------------------------------------------------------------------
# impulse responses


@dataclass
class ImpulseResponse:
    """
    A sampled impulse response from a point source to a point receiver.

    ``taps[i]`` is the response at time ``(i - lead) / sample_rate`` s after emission; ``lead`` leaves room
    for the acausal half of the fractional-delay interpolator of the earliest arrival.
    """

    taps: np.ndarray
    lead: int
    sample_rate: float


def _paths_response(delays_s, gains, sample_rate, length, fast=True):
    """Sum windowed-sinc impulses: delays (k,) s, gains (k,) -> taps (length,), lead SINC_HALF_WIDTH."""
    w = SINC_HALF_WIDTH
    tau = np.asarray(delays_s, float) * sample_rate
    n0 = np.floor(tau)
    taps = (_fast_taps if fast else fractional_delay_taps)(tau - n0) * np.asarray(gains, float)[:, None]
    idx = (n0.astype(np.int64)[:, None] + np.arange(-w + 1, w + 1)[None, :]) + w
    keep = (idx >= 0) & (idx < length)
    return np.bincount(idx[keep], weights=taps[keep], minlength=length)[:length]


def free_field_response(source, mic, sample_rate, speed_of_sound=343.0):
    """
    Direct-path impulse response in free field: delay r / c and amplitude 1 / r (r in m, >= 0.01 m).

    Parameters
    ----------
    source, mic : array_like, shape (3,)
        Positions in m.
    sample_rate : float
        Hz.
    speed_of_sound : float
        m/s.

    """
    r = max(float(np.linalg.norm(np.asarray(mic, float) - np.asarray(source, float))), _MIN_DISTANCE)
    length = int(math.floor(r / speed_of_sound * sample_rate)) + 2 * SINC_HALF_WIDTH + 1
    taps = _paths_response([r / speed_of_sound], [1.0 / r], sample_rate, length)
    return ImpulseResponse(taps, SINC_HALF_WIDTH, float(sample_rate))


def schroeder_rt60(taps, sample_rate, decay_db=(-5.0, -25.0)):
    """
    Reverberation time from Schroeder backward integration of an impulse response.

    A line is fitted to the energy decay curve between ``decay_db[0]`` and ``decay_db[1]`` (T20 by default)
    and extrapolated to -60 dB.

    Parameters
    ----------
    taps : array_like, shape (n,)
        Impulse response.
    sample_rate : float
        Hz.
    decay_db : (float, float)
        Start and end of the fitted range, dB (negative, start > end).

    Returns
    -------
    rt60 : float
        s.

    """
    h = np.asarray(taps, float)
    edc = np.cumsum((h ** 2)[::-1])[::-1]
    if edc[0] <= 0:
        raise ValueError('impulse response has no energy')
    edc_db = 10 * np.log10(np.maximum(edc / edc[0], 1e-300))
    hi, lo = decay_db
    sel = np.nonzero((edc_db <= hi) & (edc_db >= lo))[0]
    if len(sel) < 10:
        raise ValueError('energy decay curve does not span %s dB; the response is too short' % (decay_db,))
    t = sel / float(sample_rate)
    slope, _ = np.polyfit(t, edc_db[sel], 1)
    return -60.0 / slope


def _fibonacci_sphere(n):
    """Quasi-uniform unit vectors on the sphere, shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


class ShoeboxRoom:
    """
    Rectangular room ``[0, Lx] x [0, Ly] x [0, Lz]`` with uniform wall absorption set from RT60.

    The response from a source to a microphone is the image-source method (Allen & Berkley) for all images
    arriving within ``ism_time_s`` -- chosen so that about ``max_images`` images contribute, optionally also
    limited by ``max_order`` -- each with 1/r attenuation, ``beta ** order`` wall losses and an exact
    fractional delay. After ``ism_time_s`` a stochastic late tail continues: a diffuse field of plane waves
    (so that it is coherent between nearby microphones as ``sin(kd)/(kd)``) whose envelope decays by 60 dB
    per ``rt60_s`` and whose level matches the image-source energy just before the crossover.

    Parameters
    ----------
    dimensions : array_like, shape (3,)
        Room size in m.
    rt60_s : float
        Reverberation time in s (> 0).
    absorption_model : {'fitted', 'eyring', 'sabine'}
        How RT60 sets the uniform absorption coefficient alpha. 'eyring'/'sabine' use those formulas; the
        image-source energy of a shoebox then decays more slowly than the formula says (axial and grazing
        paths hit few walls), so 'fitted' (default) solves for the alpha at which the Schroeder T20 of a
        typical source/receiver response (image energies plus tail) equals ``rt60_s``.
    max_images : int
        Bound on the number of image sources (sets the image-source duration).
    max_order : int or None
        Optional cap on the reflection order of the images.
    late_tail : bool
        Add the stochastic tail after the image-source part.
    max_rir_s : float
        Bound on the impulse-response length in s; the default length covers the direct sound plus rt60_s
        (60 dB of decay).
    speed_of_sound : float
        m/s.
    seed : int
        Seed of the late tails (each source/microphone pair has its own, reproducible tail).
    floor_reflection : float or None
        Pressure reflection coefficient of the floor (the z = 0 wall) in [0, 1], frequency-independent
        (e.g. about 0.5 for a carpet's mid-band); None = the walls' ``reflection``. An image reflected
        ``f`` of its ``order`` times by the floor has the gain
        ``reflection ** (order - f) * floor_reflection ** f``.
        RT60 still sets the walls' absorption: a more absorbing floor shortens the actual reverberation.

    """

    def __init__(self, dimensions, rt60_s, absorption_model='fitted', max_images=6000, max_order=None,
                 late_tail=True, max_rir_s=1.0, speed_of_sound=343.0, seed=0, n_tail_directions=64,
                 floor_reflection=None):
        dims = np.asarray(dimensions, dtype=float).reshape(-1)
        if dims.shape != (3,) or not np.all(np.isfinite(dims)) or np.any(dims <= 0):
            raise ValueError('room dimensions must be three positive lengths in m, got %r' % (dimensions,))
        if not rt60_s > 0:
            raise ValueError('rt60_s must be positive, got %r' % (rt60_s,))
        self.dimensions = dims
        self.rt60_s = float(rt60_s)
        self.speed_of_sound = float(speed_of_sound)
        self.volume = float(np.prod(dims))
        self.surface = float(2 * (dims[0] * dims[1] + dims[0] * dims[2] + dims[1] * dims[2]))
        k = 24.0 * math.log(10.0) / self.speed_of_sound * self.volume / (self.surface * self.rt60_s)
        if absorption_model == 'sabine':
            alpha = k
        elif absorption_model == 'eyring':
            alpha = 1.0 - math.exp(-k)
        elif absorption_model == 'fitted':
            alpha = None
        else:
            raise ValueError("absorption_model must be 'fitted', 'eyring' or 'sabine', got %r"
                             % (absorption_model,))
        if alpha is not None and alpha >= 1.0:
            raise ValueError('rt60_s=%.3f s is too short for a %s m room (absorption >= 1)'
                             % (rt60_s, dims.tolist()))
        self.max_images = int(max_images)
        self.max_order = None if max_order is None else int(max_order)
        self.late_tail = bool(late_tail)
        self.max_rir_s = float(max_rir_s)
        self.seed = int(seed)
        # images within radius R of a point: about (4/3) pi R^3 / V
        radius = (3.0 * self.volume * self.max_images / (4.0 * math.pi)) ** (1.0 / 3.0)
        self.ism_time_s = radius / self.speed_of_sound
        self._tail_dirs = _fibonacci_sphere(int(n_tail_directions))
        self._image_cache = {}
        self._rir_cache = {}
        self._tail_noise_cache = {}
        if alpha is None:
            alpha = self._fit_absorption(1.0 - math.exp(-k))
        self.absorption = alpha
        self.reflection = math.sqrt(1.0 - alpha)
        if floor_reflection is not None:
            floor_reflection = float(floor_reflection)
            if not 0.0 <= floor_reflection <= 1.0:
                raise ValueError(f'floor_reflection must be in [0, 1], got {floor_reflection}')
        self.floor_reflection = floor_reflection

    def _fit_absorption(self, alpha_eyring):
        """Alpha at which the Schroeder T20 of a typical response (energies of the images, tail) is rt60_s."""
        from scipy.optimize import brentq
        src = self.dimensions * np.array([0.3, 0.4, 0.45])
        rcv = self.dimensions * np.array([0.65, 0.6, 0.5])
        pos, order = self.image_sources(src)
        r = np.maximum(np.linalg.norm(pos - rcv, axis=1), _MIN_DISTANCE)
        keep = r <= self.ism_time_s * self.speed_of_sound
        r, order = r[keep], order[keep].astype(float)
        dt = 1e-3
        n_bins = int(math.ceil(self.ism_time_s / dt))
        which = np.minimum((r / self.speed_of_sound / dt).astype(int), n_bins - 1)
        n_tail = int(math.ceil(self.rt60_s * 1.5 / dt))
        t_tail = (n_bins + np.arange(n_tail) + 0.5) * dt
        rate = 6.0 * math.log(10.0) / self.rt60_s
        win = int(0.02 / dt)
        t_win = (n_bins - win / 2.0) * dt

        def t20_error(alpha):
            e = np.bincount(which, weights=(1.0 - alpha) ** order / r ** 2, minlength=n_bins)
            e_tail = np.mean(e[-win:]) * np.exp(-rate * (t_tail - t_win)) if self.late_tail else []
            edc = np.cumsum(np.concatenate([e, e_tail])[::-1])[::-1]
            edc_db = 10 * np.log10(np.maximum(edc / edc[0], 1e-300))
            sel = np.nonzero((edc_db <= -5.0) & (edc_db >= -25.0))[0]
            if len(sel) < 3:
                return -self.rt60_s if alpha > 0.5 else self.rt60_s
            slope = np.polyfit(sel * dt, edc_db[sel], 1)[0]
            return -60.0 / slope - self.rt60_s

        lo, hi = 1e-3, 0.99
        if t20_error(lo) * t20_error(hi) > 0:
            return alpha_eyring
        return float(brentq(t20_error, lo, hi, xtol=1e-5))

    def contains(self, points, margin=0.0):
        """Tell whether points (n, 3) m lie inside the room, ``margin`` m from every wall: (n,) bool."""
        p = np.atleast_2d(np.asarray(points, float))
        return np.all((p >= margin) & (p <= self.dimensions - margin), axis=1)

    def image_sources(self, source):
        """
        Image sources of a source, up to ``ism_time_s`` (and ``max_order``).

        Parameters
        ----------
        source : array_like, shape (3,)
            Source position in m, inside the room.

        Returns
        -------
        positions : ndarray, shape (k, 3)
            Image positions in m (the source itself is order 0).
        orders : ndarray, shape (k,)
            Number of wall reflections of each image.

        """
        return self._images(source)[:2]

    def _images(self, source):
        """`image_sources` plus the number of floor reflections (k,) of each image."""
        src = np.asarray(source, float).reshape(3)
        if not self.contains(src[None])[0]:
            raise ValueError('source %s m lies outside the room %s m'
                             % (src.tolist(), self.dimensions.tolist()))
        key = tuple(np.round(src, 9))
        got = self._image_cache.get(key)
        if got is not None:
            return got
        reach, axes_pos, axes_ord, floor_ord = self._image_axes(src)
        # the lattice is the outer product of the three axes: test distances per axis, then gather the kept
        centre = self.dimensions / 2.0
        d2 = [(axes_pos[ax] - centre[ax]) ** 2 for ax in range(3)]
        inside = d2[0][:, None, None] + d2[1][None, :, None] + d2[2][None, None, :] <= reach * reach
        if self.max_order is not None:
            inside &= (axes_ord[0][:, None, None] + axes_ord[1][None, :, None]
                       + axes_ord[2][None, None, :]) <= self.max_order
        ix, iy, iz = np.nonzero(inside)
        got = (np.stack([axes_pos[0][ix], axes_pos[1][iy], axes_pos[2][iz]], axis=1),
               axes_ord[0][ix] + axes_ord[1][iy] + axes_ord[2][iz], floor_ord[iz])
        if len(self._image_cache) > 64:
            self._image_cache.pop(next(iter(self._image_cache)))
        self._image_cache[key] = got
        return got

    def _image_axes(self, src):
        """
        Per-axis image coordinates of source ``src`` (3,) m: ``(reach m, positions, orders, floor)``.

        Along each axis the images of a shoebox sit at ``(1 - 2 q) s + 2 m L`` (``q`` in {0, 1}, ``m``
        integer) with reflection order ``|m - q| + |m|``: ``|m - q|`` reflections by the wall at 0 and
        ``|m|`` by the wall at ``L``. ``positions`` and ``orders`` hold one (k,) array per axis, covering
        every image within ``reach`` of the room centre; ``floor`` (k,) the z axis's reflections at 0.
        """
        reach = self.ism_time_s * self.speed_of_sound + float(np.linalg.norm(self.dimensions))
        axes_pos, axes_ord = [], []
        for ax in range(3):
            L = self.dimensions[ax]
            m = np.arange(-int(math.ceil(reach / (2 * L))) - 1, int(math.ceil(reach / (2 * L))) + 2)
            mm, qq = np.meshgrid(m, np.array([0, 1]), indexing='ij')
            axes_pos.append(((1 - 2 * qq) * src[ax] + 2 * mm * L).ravel())
            axes_ord.append((np.abs(mm - qq) + np.abs(mm)).ravel())
        return reach, axes_pos, axes_ord, np.abs(mm - qq).ravel()

    def _reference_image_sources(self, source):
        """Compute `image_sources` the direct way (full meshgrid), to test the fast form against."""
        return self._reference_images(source)[:2]

    def _reference_images(self, source):
        src = np.asarray(source, float).reshape(3)
        reach, axes_pos, axes_ord, floor_ord = self._image_axes(src)
        px, py, pz = np.meshgrid(*axes_pos, indexing='ij')
        ox, oy, oz = np.meshgrid(*axes_ord, indexing='ij')
        floor = np.meshgrid(axes_ord[0], axes_ord[1], floor_ord, indexing='ij')[2].ravel()
        pos = np.stack([px.ravel(), py.ravel(), pz.ravel()], axis=1)
        order = (ox + oy + oz).ravel()
        keep = np.linalg.norm(pos - self.dimensions / 2.0, axis=1) <= reach
        if self.max_order is not None:
            keep &= order <= self.max_order
        return pos[keep], order[keep], floor[keep]

    @staticmethod
    @functools.lru_cache(maxsize=8)
    def _highpass(sample_rate):
        return sps.butter(2, HIGHPASS_HZ / (sample_rate / 2.0), btype='high', output='sos')

    def rir_length(self, sample_rate):
        """Return the number of taps of every impulse response of this room at ``sample_rate`` Hz."""
        diag = float(np.linalg.norm(self.dimensions))
        dur = min(diag / self.speed_of_sound + self.rt60_s, self.max_rir_s)
        return int(math.ceil(dur * sample_rate)) + 2 * SINC_HALF_WIDTH + 1

    def impulse_response(self, source, mic, sample_rate):
        """
        Room impulse response from ``source`` (3,) m to ``mic`` (3,) m at ``sample_rate`` Hz.

        Returns
        -------
        ImpulseResponse
            ``rir_length(sample_rate)`` taps; cached per (source, mic) position.

        """
        src = np.asarray(source, float).reshape(3)
        mic = np.asarray(mic, float).reshape(3)
        key = (tuple(np.round(src, 9)), tuple(np.round(mic, 9)), float(sample_rate))
        got = self._rir_cache.get(key)
        if got is not None:
            return got
        ir = self._compute_response(src, mic, float(sample_rate), fast=True)
        if len(self._rir_cache) > 256:
            self._rir_cache.pop(next(iter(self._rir_cache)))
        self._rir_cache[key] = ir
        return ir

    def _reference_impulse_response(self, source, mic, sample_rate):
        """`impulse_response` by the direct formulas (no table, no cache), to test the fast path against."""
        return self._compute_response(np.asarray(source, float).reshape(3), np.asarray(mic, float).reshape(3),
                                      float(sample_rate), fast=False)

    def _compute_response(self, src, mic, fs, fast):
        c = self.speed_of_sound
        length = self.rir_length(fs)
        pos, order, floor = self._images(src) if fast else self._reference_images(src)
        dist = np.maximum(np.linalg.norm(pos - mic, axis=1), _MIN_DISTANCE)
        t_cross = self.ism_time_s
        keep = dist / c <= t_cross
        if self.floor_reflection is None:
            gains = self.reflection ** order[keep] / dist[keep]
        else:
            f = floor[keep]
            gains = self.reflection ** (order[keep] - f) * self.floor_reflection ** f / dist[keep]
        taps = _paths_response(dist[keep] / c, gains, fs, length, fast=fast)
        # frequency-independent positive reflections pile up a large DC/infrasonic component (Allen and
        # Berkley's remark); the same causal high-pass on every response keeps all relative delays exact
        taps = sps.sosfilt(self._highpass(fs), taps)
        lead = SINC_HALF_WIDTH
        i_cross = int(t_cross * fs) + lead
        if self.late_tail and i_cross < length - 1:
            taps += self._tail(src, mic, taps, i_cross, fs, length, fast=fast)
        return ImpulseResponse(taps, lead, fs)

    def _tail_noise(self, src, n_rows, n_cols):
        """Return the tail's plane-wave signals of a source, (n_rows, n_cols); shared by its microphones."""
        key = (tuple(np.round(src, 6)), n_rows, n_cols)
        got = self._tail_noise_cache.get(key)
        if got is None:
            rng = np.random.default_rng(_seed_from(self.seed, 'tail', np.round(src, 6)))
            got = rng.standard_normal((n_rows, n_cols))
            if len(self._tail_noise_cache) >= 8:
                self._tail_noise_cache.pop(next(iter(self._tail_noise_cache)))
            self._tail_noise_cache[key] = got
        return got

    def _tail(self, src, mic, taps, i_cross, fs, length, fast=True):
        w = SINC_HALF_WIDTH
        win = max(int(0.02 * fs), 8)
        e0 = float(np.mean(taps[max(i_cross - win, 0):i_cross - w] ** 2))  # away from the cut's sinc skirts
        t_ref = (i_cross - w - win / 2.0) / fs
        n_t = length - i_cross
        dirs = self._tail_dirs
        pad = int(math.ceil(float(np.linalg.norm(self.dimensions)) / self.speed_of_sound * fs)) + 2 * w
        tau = -(dirs @ mic) / self.speed_of_sound * fs   # plane-wave delays in samples
        n0 = np.floor(tau).astype(int)
        if fast:
            noise = self._tail_noise(src, len(dirs), n_t + 2 * pad)
            field = _delay_and_sum(noise, pad - n0 - w, _fast_taps(tau - n0), n_t)
        else:
            rng = np.random.default_rng(_seed_from(self.seed, 'tail', np.round(src, 6)))
            noise = rng.standard_normal((len(dirs), n_t + 2 * pad))
            ftaps = fractional_delay_taps(tau - n0)
            field = np.zeros(n_t)
            for k in range(len(dirs)):
                # field[t] = sum_j ftaps[k, j] * noise_k[t - n0 - (j - w + 1)]
                start = pad - n0[k] - w
                seg = noise[k, start:start + n_t + 2 * w - 1]
                field += np.convolve(seg, ftaps[k], mode='valid')
        field /= math.sqrt(len(dirs))
        t = (i_cross + np.arange(n_t)) / fs
        env = np.sqrt(e0) * np.exp(-3.0 * math.log(10.0) * (t - t_ref) / self.rt60_s)
        out = np.zeros(length)
        out[i_cross:] = field * env
        return out


# ----------------------------------------------------------------------------------------------------------
# the scene


def perturb_positions(positions, sigma, rng):
    """
    Microphone positions as a noisy localizer would report them.

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        True positions in m.
    sigma : float or array_like, shape (n,)
        Standard deviation of the isotropic Gaussian error per axis, m.
    rng : numpy.random.Generator or int
        Randomness of the errors.

    Returns
    -------
    reported : ndarray, shape (n, 3)

    """
    p = np.asarray(positions, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError('positions must have shape (n, 3), got %s' % (p.shape,))
    s = np.broadcast_to(np.asarray(sigma, float), (p.shape[0],))
    if np.any(s < 0):
        raise ValueError('sigma must be non-negative')
    return p + _check_rng(rng).standard_normal(p.shape) * s[:, None]


def _db_to_amp(db):
    return 0.0 if db is None else 10.0 ** (float(db) / 20.0)


COMPONENTS = ('source', 'ambient', 'ego', 'sensor')


class AcousticScene:
    """
    A sound source in a room (or free field) plus ambient, ego and sensor noise, rendered at microphones.

    Parameters
    ----------
    room : ShoeboxRoom or None
        None for free field.
    source_position : array_like, shape (3,)
        m.
    sample_rate : float
        Hz.
    source_signal : array_like, shape (n,)
        Pressure at 1 m from the source; repeated periodically when ``loop_source`` (else silent outside
        ``[0, n)``). Levels are in dB relative to its mean square.
    ambient_noise_db : float or None
        Level of the diffuse ambient noise at each microphone, dB re the source signal power; None = off.
    ego_noise_db : float or None
        Level of the robot's ego-noise 1 m from its (per-render) position, dB; None = off.
    sensor_noise_db : float or None
        Level of the independent white noise of each microphone, dB; None = off.
    speed_of_sound : float
        m/s; must equal the room's.
    ambient_spectrum : str
        Spectrum of the ambient noise, see ``spectrum_filter``.
    n_diffuse_directions : int
        Number of uncorrelated plane waves forming the diffuse ambient field.
    loop_source : bool
        Repeat the source signal periodically (for streaming); otherwise it plays once from t = 0.
    seed : int
        Seed of all noise components.

    """

    def __init__(self, room, source_position, sample_rate, source_signal, ambient_noise_db=None,
                 ego_noise_db=None, sensor_noise_db=None, speed_of_sound=343.0,
                 ambient_spectrum='ventilation', n_diffuse_directions=128, loop_source=True, seed=0):
        if room is not None and abs(room.speed_of_sound - speed_of_sound) > 1e-9:
            raise ValueError('speed_of_sound %.3f differs from the room\'s %.3f m/s'
                             % (speed_of_sound, room.speed_of_sound))
        self.room = room
        self.source_position = np.asarray(source_position, float).reshape(3)
        if room is not None and not room.contains(self.source_position[None])[0]:
            raise ValueError('source position %s m is outside the room' % (self.source_position.tolist(),))
        self.sample_rate = float(sample_rate)
        sig = np.asarray(source_signal, float).reshape(-1)
        if sig.size == 0 or not np.all(np.isfinite(sig)):
            raise ValueError('source_signal must be a non-empty finite 1D array')
        self.source_signal = sig
        self.signal_power = float(np.mean(sig ** 2))
        if self.signal_power <= 0:
            raise ValueError('source_signal is silent')
        self.ambient_noise_db = ambient_noise_db
        self.ego_noise_db = ego_noise_db
        self.sensor_noise_db = sensor_noise_db
        self.speed_of_sound = float(speed_of_sound)
        self.loop_source = bool(loop_source)
        self.seed = int(seed)
        self._dirs = _fibonacci_sphere(int(n_diffuse_directions))
        self._ambient_white = _BlockNoise(_seed_from(seed, 'ambient'), len(self._dirs))
        self._ambient_taps = spectrum_filter(ambient_spectrum, self.sample_rate)
        rng = np.random.default_rng(_seed_from(seed, 'ego-tones'))
        hum = rng.uniform(90.0, 130.0)
        tones = [(hum * k, 0.3 / k, rng.uniform(0, 2 * np.pi)) for k in (1, 2, 3)]
        self._ego = _ShapedNoise(_seed_from(seed, 'ego'), spectrum_filter('ego', self.sample_rate),
                                 self.sample_rate, tones)
        self._sensor_seed = _seed_from(seed, 'sensor')
        self._sensor_noise = {}
        self._spectra = {}
        # False: the direct formulas everywhere (reference for tests; the same signals within 1e-9)
        self.fast = True

    # -- signals of the point sources at arbitrary sample ranges
    def _source_segment(self, start, n):
        idx = np.arange(start, start + n)
        if self.loop_source:
            return self.source_signal[idx % self.source_signal.size]
        out = np.zeros(n)
        ok = (idx >= 0) & (idx < self.source_signal.size)
        out[ok] = self.source_signal[idx[ok]]
        return out

    def _response(self, src, mic):
        if self.room is None:
            return free_field_response(src, mic, self.sample_rate, self.speed_of_sound)
        if self.fast:
            return self.room.impulse_response(src, mic, self.sample_rate)
        return self.room._reference_impulse_response(src, mic, self.sample_rate)

    def _spectrum(self, taps, n_fft):
        """Return the rfft of a filter at ``n_fft`` points, cached per filter object while it is in use."""
        key = (id(taps), n_fft)
        got = self._spectra.get(key)
        if got is None or got[0] is not taps:
            got = (taps, np.fft.rfft(taps, n_fft))
            if len(self._spectra) >= 64:
                self._spectra.pop(next(iter(self._spectra)))
            self._spectra[key] = got
        return got[1]

    def _render_point(self, segment_fn, src, mics, a, n):
        out = np.zeros((len(mics), n))
        if not self.fast:
            for m, p in enumerate(mics):
                ir = self._response(src, p)
                L = len(ir.taps)
                seg = segment_fn(a - L + 1 + ir.lead, n + L - 1)
                out[m] = sps.fftconvolve(seg, ir.taps, mode='valid')
            return out
        # microphones whose responses have the same length and lead share one input segment and its FFT;
        # the circular convolution of n_fft >= segment length is exact on the 'valid' part
        groups = {}
        for m, p in enumerate(mics):
            ir = self._response(src, p)
            groups.setdefault((len(ir.taps), ir.lead), []).append((m, ir))
        for (L, lead), members in groups.items():
            seg = segment_fn(a - L + 1 + lead, n + L - 1)
            n_fft = sp_fft.next_fast_len(n + L - 1, real=True)
            spec = np.fft.rfft(seg, n_fft)
            for m, ir in members:
                out[m] = np.fft.irfft(spec * self._spectrum(ir.taps, n_fft), n_fft)[L - 1:L - 1 + n]
        return out

    def _render_diffuse(self, mics, a, n):
        w = SINC_HALF_WIDTH
        lf = len(self._ambient_taps)
        a_ext, n_ext = a - lf + 1, n + lf - 1
        tau = -(mics @ self._dirs.T) / self.speed_of_sound * self.sample_rate   # (n_mics, n_dirs) samples
        n0 = np.floor(tau).astype(np.int64)
        lo = a_ext - int(n0.max()) - w
        hi = a_ext + n_ext - int(n0.min()) + w
        white = self._ambient_white.segment(lo, hi - lo)
        out = np.zeros((len(mics), n))
        n_fft = sp_fft.next_fast_len(n_ext, real=True)
        for m in range(len(mics)):
            starts = a_ext - n0[m] - w - lo
            if self.fast:
                field = _delay_and_sum(white, starts, _fast_taps(tau[m] - n0[m]), n_ext)
            else:
                ftaps = fractional_delay_taps(tau[m] - n0[m])
                field = np.zeros(n_ext)
                for k in range(len(self._dirs)):
                    s = starts[k]
                    field += np.convolve(white[k, s:s + n_ext + 2 * w - 1], ftaps[k], mode='valid')
            field /= math.sqrt(len(self._dirs))
            if lf == 1:
                out[m] = field
            elif self.fast:
                spec = np.fft.rfft(field, n_fft) * self._spectrum(self._ambient_taps, n_fft)
                out[m] = np.fft.irfft(spec, n_fft)[lf - 1:lf - 1 + n]
            else:
                out[m] = sps.fftconvolve(field, self._ambient_taps, mode='valid')
        return out

    def _render_sensor(self, n_mics, a, n):
        gen = self._sensor_noise.get(n_mics)
        if gen is None:
            gen = self._sensor_noise[n_mics] = _BlockNoise(self._sensor_seed, n_mics)
        return gen.segment(a, n)

    def render_components(self, mic_positions, start_s, n_samples, ego_noise_position=None, unit=False,
                          include=COMPONENTS):
        """
        Each component of the microphone signals separately.

        Parameters
        ----------
        mic_positions : array_like, shape (n_mics, 3)
            True microphone positions in m (row i is channel i; the sensor noise of a channel depends on i).
        start_s : float
            Time of the first sample in s (rounded to the nearest sample).
        n_samples : int
            Number of samples per microphone.
        ego_noise_position : array_like, shape (3,) or None
            Where the robot's ego-noise source is during this piece; None = no ego-noise.
        unit : bool
            Render the noise components at 0 dB instead of their set levels (used for calibration).
        include : sequence of str
            Components to render, a subset of ``COMPONENTS``.

        Returns
        -------
        dict
            'source', 'ambient', 'ego', 'sensor' -> ndarray (n_mics, n_samples); components that are
            switched off (level None, or no ego position) are absent.

        """
        mics = np.asarray(mic_positions, float)
        if mics.ndim != 2 or mics.shape[1] != 3 or not np.all(np.isfinite(mics)):
            raise ValueError('mic_positions must be a finite (n_mics, 3) array in m, got shape %s'
                             % (mics.shape,))
        n = int(n_samples)
        if n <= 0:
            raise ValueError('n_samples must be positive, got %r' % (n_samples,))
        bad = set(include) - set(COMPONENTS)
        if bad:
            raise ValueError('unknown components %s; expected a subset of %s' % (sorted(bad), COMPONENTS))
        a = int(round(float(start_s) * self.sample_rate))
        out = {}
        if 'source' in include:
            out['source'] = self._render_point(self._source_segment, self.source_position, mics, a, n)
        if 'ambient' in include and (self.ambient_noise_db is not None or unit):
            g = 1.0 if unit else _db_to_amp(self.ambient_noise_db)
            out['ambient'] = g * self._render_diffuse(mics, a, n)
        if 'ego' in include and ego_noise_position is not None and (self.ego_noise_db is not None or unit):
            ego = np.asarray(ego_noise_position, float).reshape(3)
            if self.room is not None and not self.room.contains(ego[None])[0]:
                raise ValueError('ego-noise position %s m is outside the room' % (ego.tolist(),))
            g = 1.0 if unit else _db_to_amp(self.ego_noise_db)
            out['ego'] = g * self._render_point(self._ego.segment, ego, mics, a, n)
        if 'sensor' in include and (self.sensor_noise_db is not None or unit):
            g = 1.0 if unit else _db_to_amp(self.sensor_noise_db)
            out['sensor'] = g * self._render_sensor(len(mics), a, n)
        return out

    def render(self, mic_positions, start_s, n_samples, ego_noise_position=None):
        """
        Microphone signals: source through the room plus all noise components at their set levels.

        Consecutive calls with ``start_s`` advancing by ``n_samples / sample_rate`` continue each other
        seamlessly for a fixed geometry. When microphones move, each call uses the positions it is given
        (piecewise-static geometry).

        Parameters
        ----------
        mic_positions : array_like, shape (n_mics, 3)
            True positions in m.
        start_s : float
            s.
        n_samples : int
            Number of samples per microphone.
        ego_noise_position : array_like, shape (3,) or None
            Position of the ego-noise source in m during this piece.

        Returns
        -------
        frames : ndarray, shape (n_mics, n_samples)

        """
        comps = self.render_components(mic_positions, start_s, n_samples, ego_noise_position)
        return sum(comps.values())

    def component_powers(self, mic_positions, ego_noise_position=None, unit=False, duration_s=None):
        """
        Mean square of each component at each microphone.

        The source power is measured over one period of the source signal (or ``duration_s``), the noise
        powers over 4 s (or ``duration_s``).

        Returns
        -------
        dict
            component name -> ndarray (n_mics,).

        """
        fs = self.sample_rate
        n_src = int(round(duration_s * fs)) if duration_s else self.source_signal.size
        n_noise = int(round(duration_s * fs)) if duration_s else int(4 * fs)
        comps = self.render_components(mic_positions, 0.0, n_src, include=('source',))
        comps.update(self.render_components(mic_positions, 0.0, n_noise, ego_noise_position, unit,
                                            include=COMPONENTS[1:]))
        return {name: np.mean(x ** 2, axis=1) for name, x in comps.items()}

    def snr_db(self, mic_positions, ego_noise_position=None):
        """Return the SNR at each microphone, dB: source power over the sum of noise powers, (n_mics,)."""
        p = self.component_powers(mic_positions, ego_noise_position)
        noise = sum(v for k, v in p.items() if k != 'source')
        if np.isscalar(noise) and noise == 0:
            return np.full(len(p['source']), np.inf)
        return 10 * np.log10(p['source'] / noise)

    def set_noise_for_snr(self, mic_positions, snr_db, ego_noise_position=None):
        """
        Shift all noise levels by one common offset so that the mean SNR (dB) over the mics is ``snr_db``.

        The ratios between ambient, ego and sensor noise stay as set; at least one must be on.

        Returns
        -------
        offset_db : float
            The shift applied to every noise level.

        """
        levels = {'ambient': self.ambient_noise_db, 'ego': self.ego_noise_db, 'sensor': self.sensor_noise_db}
        if all(v is None for v in levels.values()):
            raise ValueError('set a level for at least one noise component before calibrating the SNR')
        p = self.component_powers(mic_positions, ego_noise_position, unit=True)
        noise_unit = sum(p[k] * 10 ** (levels[k] / 10.0) for k in levels if levels[k] is not None and k in p)
        if np.isscalar(noise_unit):
            raise ValueError('no noise component reaches the microphones (ego-noise without a position?)')
        # mean over mics of 10 log10(S / (g N)) = snr  ->  g in dB is the mean log ratio minus snr
        offset = float(np.mean(10 * np.log10(p['source'] / noise_unit)) - snr_db)
        if self.ambient_noise_db is not None:
            self.ambient_noise_db = self.ambient_noise_db + offset
        if self.ego_noise_db is not None:
            self.ego_noise_db = self.ego_noise_db + offset
        if self.sensor_noise_db is not None:
            self.sensor_noise_db = self.sensor_noise_db + offset
        return offset
