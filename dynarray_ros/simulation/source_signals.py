# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Source signals: synthetic speech, music, an FM-radio-like mix and noises, normalised to unit RMS."""

import math

import numpy as np
from scipy import signal as sps

from dynarray_ros.simulation.noise_signals import as_generator

SIGNAL_KINDS = ('speech', 'music', 'radio', 'noise', 'white', 'pink')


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
    rng = as_generator(rng)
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
