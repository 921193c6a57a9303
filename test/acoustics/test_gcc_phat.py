# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""GCC-PHAT physics: fractional-delay peaks, exactness of the chirp-z tables, degenerate inputs."""

import numpy as np
import pytest

from dynarray_ros.acoustics.gcc_phat import (band_bins, bin_omegas, channel_spectra, delay_table,
                                             DelayTablePlan, direct_energy, evaluate_plans, gcc_phat,
                                             gcc_phat_pairs, phat_cross_spectra, PlanBatch,
                                             SINGLE_PRECISION_ULPS)

FS = 11025.0
N = 2048


def _shifted(x, delay_samples):
    """Circularly delay ``x`` by a fractional number of samples with a frequency-domain phase shift."""
    n = x.size
    f = np.fft.rfftfreq(n)
    return np.fft.irfft(np.fft.rfft(x) * np.exp(-2j * np.pi * f * delay_samples), n)


@pytest.mark.parametrize('window', ['boxcar', 'hann'])
@pytest.mark.parametrize('delay', [3.37, -7.81, 0.5])
def test_peak_at_fractional_delay_within_one_step(window, delay):
    rng = np.random.default_rng(3)
    x_a = rng.normal(size=N)
    x_b = _shifted(x_a, delay)                  # b hears the sound `delay` samples after a
    table = delay_table(0.3 / 343.0, 2000)      # a 0.3 m pair: +-9.6 samples
    e = gcc_phat(x_a, x_b, FS, table, window=window)
    step = table[1] - table[0]
    assert abs(table[np.argmax(e)] - delay / FS) <= step
    assert e.max() > 0.9                        # one coherent broadband source
    assert np.all(np.abs(e) <= 1.0 + 1e-9)


def test_peak_with_noise_and_band():
    rng = np.random.default_rng(4)
    x_a = rng.normal(size=N)
    x_b = _shifted(x_a, 12.25) + 0.5 * rng.normal(size=N)
    x_a = x_a + 0.5 * rng.normal(size=N)
    table = delay_table(1.0 / 343.0, 2000)
    e = gcc_phat(x_a, x_b, FS, table, band=(300.0, 4000.0))
    assert abs(table[np.argmax(e)] * FS - 12.25) <= (table[1] - table[0]) * FS


@pytest.mark.parametrize('n, band', [(2048, None), (2047, None), (2048, (250.0, 3100.0))])
def test_chirp_z_table_equals_direct_sum(n, band):
    rng = np.random.default_rng(5)
    frames = rng.normal(size=(3, n))
    pairs = np.array([[0, 1], [0, 2], [2, 1]])
    max_delays = np.array([0.3, 2.0, 5.5]) / 343.0
    energies, delays = gcc_phat_pairs(frames, FS, pairs, max_delays, n_delays=1500, band=band)
    bins = band_bins(n, FS, band)
    cross = phat_cross_spectra(channel_spectra(frames), pairs, bins, n_fft_is_odd=n % 2 == 1)
    omegas = bin_omegas(bins, n, FS)
    for p in range(3):
        np.testing.assert_allclose(delays[p], delay_table(max_delays[p], 1500))
        ref = direct_energy(cross[p], omegas, delays[p])
        assert np.max(np.abs(energies[p] - ref)) < 1e-9


def test_irregular_delays_use_direct_sum_consistently():
    rng = np.random.default_rng(6)
    x_a, x_b = rng.normal(size=(2, N))
    table = delay_table(0.002, 400)
    pick = np.sort(rng.choice(400, 50, replace=False))
    np.testing.assert_allclose(gcc_phat(x_a, x_b, FS, table[pick]), gcc_phat(x_a, x_b, FS, table)[pick],
                               atol=1e-9)


def test_pairs_find_each_pairs_delay_and_sign():
    rng = np.random.default_rng(7)
    s = rng.normal(size=N)
    lags = [0.0, 2.6, -4.1]                     # arrival of each microphone, samples
    frames = np.stack([_shifted(s, d) for d in lags])
    pairs = np.array([[0, 1], [0, 2], [1, 2], [2, 1]])
    energies, delays = gcc_phat_pairs(frames, FS, pairs, np.full(4, 1.0 / 343.0))
    for p, (a, b) in enumerate(pairs):
        peak = delays[p][np.argmax(energies[p])] * FS
        assert abs(peak - (lags[b] - lags[a])) <= (delays[p][1] - delays[p][0]) * FS


def test_zero_channels_give_zero_energy_not_nan():
    rng = np.random.default_rng(8)
    x = rng.normal(size=N)
    z = np.zeros(N)
    table = delay_table(0.001, 100)
    for a, b in [(x, z), (z, x), (z, z)]:
        e = gcc_phat(a, b, FS, table)
        assert np.all(np.isfinite(e)) and np.all(e == 0.0)
    # a band-limited signal has ~zero bins outside its band: no blow-up there
    tone = np.sin(2 * np.pi * 1000.0 * np.arange(N) / FS)
    e = gcc_phat(tone, _shifted(tone, 1.0), FS, table)
    assert np.all(np.isfinite(e)) and np.all(np.abs(e) <= 1.0 + 1e-9)


def test_input_validation():
    with pytest.raises(ValueError, match='max_delay_s'):
        delay_table(0.0)
    with pytest.raises(ValueError, match='n_delays'):
        delay_table(0.001, 1)
    with pytest.raises(ValueError, match='band'):
        band_bins(N, FS, (3000.0, 1000.0))
    with pytest.raises(ValueError, match='no FFT bin'):
        band_bins(16, FS, (10.0, 20.0))
    with pytest.raises(ValueError, match='different microphones'):
        gcc_phat_pairs(np.zeros((2, 64)), FS, [[0, 0]], [0.001])
    with pytest.raises(ValueError, match='pair indices'):
        gcc_phat_pairs(np.zeros((2, 64)), FS, [[0, 2]], [0.001])


def test_phat_beta_keeps_peak_and_normalisation():
    rng = np.random.default_rng(9)
    s = rng.normal(size=N)
    # a coloured source: PHAT-beta keeps part of the magnitude weighting
    coloured = np.fft.irfft(np.fft.rfft(s) / (1.0 + np.fft.rfftfreq(N, 1.0 / FS) / 500.0), N)
    frames = np.stack([coloured, _shifted(coloured, 4.4)])
    bins = band_bins(N, FS)
    table = delay_table(0.5 / 343.0, 600)
    omegas = bin_omegas(bins, N, FS)
    for beta in (1.0, 0.8, 0.5, 0.0):
        cross = phat_cross_spectra(channel_spectra(frames, 'boxcar'), [[0, 1]], bins, beta=beta)[0]
        e = direct_energy(cross, omegas, table)
        assert np.sum(np.abs(cross)) == pytest.approx(1.0)
        assert np.all(np.abs(e) <= 1.0 + 1e-9)
        assert abs(table[np.argmax(e)] * FS - 4.4) <= (table[1] - table[0]) * FS


def test_evaluate_plans_matches_each_plan_bit_for_bit():
    """Plans sharing an FFT length are batched; every pair's energies keep the bits of its own plan."""
    rng = np.random.default_rng(31)
    n_fft, fs = 2048, 11025.0
    bins = band_bins(n_fft, fs)
    # three tables of one FFT length (different delay ranges) and two of other lengths
    layouts = [(0.3 / 343.0, 2000), (2.0 / 343.0, 2000), (3.1 / 343.0, 2000), (4.4 / 343.0, 2224),
               (6.0 / 343.0, 3857)]
    plans = [DelayTablePlan(bins, n_fft, fs, -d, 2 * d / (n - 1), n) for d, n in layouts]
    assert len({p.fft_len for p in plans}) == 3
    cross = rng.normal(size=(len(plans), bins.size)) + 1j * rng.normal(size=(len(plans), bins.size))
    batched = evaluate_plans(plans, cross)
    for plan, row, got in zip(plans, cross, batched):
        assert got.shape == (plan.n_delays,)
        assert got.tobytes() == plan.evaluate(row).tobytes()


def test_plan_batch_weights_are_single_precision_weighted_energies():
    rng = np.random.default_rng(8)
    n_fft, fs = 2048, 11025.0
    bins = band_bins(n_fft, fs)
    layouts = [(0.02, 3826), (0.001, 2000), (0.015, 3000), (0.001, 2000)]
    plans = [DelayTablePlan(bins, n_fft, fs, -d, 2 * d / (n - 1), n) for d, n in layouts]
    batch = PlanBatch(plans)
    assert batch.same_plans(list(plans)) and not batch.same_plans(plans[::-1])
    worst = 0.0
    for trial in range(5):
        cross = rng.normal(size=(len(plans), bins.size)) + 1j * rng.normal(size=(len(plans), bins.size))
        weights = rng.random(len(plans))
        for p, got in enumerate(batch.evaluate(cross, weights)):
            want = plans[p].evaluate(cross[p]) * weights[p]
            assert got.dtype == np.float32 and got.flags.c_contiguous and got.shape == want.shape
            ulp = np.spacing(np.float32(np.abs(want).max()))
            worst = max(worst, float(np.abs(got - want).max() / ulp))
    # within the stated rounding, and not exact: the single-precision path is the one taken
    assert 0.0 < worst <= SINGLE_PRECISION_ULPS
