# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Simulated receiver latency: exact integer shifts, fractional delays matching a band-limited shift."""

import numpy as np
import pytest

from dynarray_ros.simulation.channel_latency import delay_rows
from dynarray_ros.simulation.fractional_delay import SINC_HALF_WIDTH

FS = 11025.0


def test_integer_sample_latency_is_an_exact_shift():
    x = np.random.default_rng(0).standard_normal((2, 500))
    y = delay_rows(x, [0.0, 7 / FS], FS)
    # the windowed sinc at integer arguments is zero to rounding (~1e-17)
    np.testing.assert_allclose(y[0], x[0], atol=1e-12)
    np.testing.assert_allclose(y[1, 7:], x[1, :-7], atol=1e-12)
    np.testing.assert_allclose(y[1, :7], 0.0, atol=1e-12)


def test_fractional_latency_matches_the_band_limited_shift():
    # a band-limited signal (well below Nyquist) shifted by 3.37 samples through its spectrum
    n = 4096
    rng = np.random.default_rng(1)
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n)
    spec[f > 0.35] = 0
    x = np.fft.irfft(spec, n)
    d = 3.37
    shifted = np.fft.irfft(spec * np.exp(-2j * np.pi * f * d), n)
    y = delay_rows(x[None], [d / FS], FS)[0]
    core = slice(200, n - 200)      # away from the circular wrap of the reference and the silent start
    assert np.max(np.abs(y[core] - shifted[core])) < 1e-3 * np.max(np.abs(x))
    # a latency beyond the interpolator's reach leaves silence in front
    late = delay_rows(x[None], [(SINC_HALF_WIDTH + 10) / FS], FS)[0]
    assert np.all(late[:10] == 0)


def test_bad_latencies_are_refused():
    with pytest.raises(ValueError):
        delay_rows(np.zeros((2, 10)), [0.0], FS)
    with pytest.raises(ValueError):
        delay_rows(np.zeros((1, 10)), [-1e-3], FS)
