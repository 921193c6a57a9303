# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Source levels (``acoustics.source_level``) on free-field signals, and the rank they give.

- ``gcc_phat.cross_power_spectra`` is scaled so that its delayed sum is the pair's cross-covariance;
- a source's level is its mean square at 1 m whatever the microphones' distances, two sources 6 dB apart
  are told apart by 6 dB, and a point where no source is holds far less;
- the stored tables read what the direct sum of the spectra gives, at the store's speed and 20 % below;
- packets at the same microphone positions are summed into one geometry, at most ``max_geometries`` kept;
- ``rank_by_level`` puts a louder further source first and nothing else.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics.gcc_phat import band_bins, channel_spectra, cross_power_spectra
from dynarray_ros.acoustics.source_level import level_db, rank_by_level, SourceLevels

FS = 16000.0
N = 1024
C = 343.0


def _delayed(signal, delay_s):
    """``signal`` delayed by ``delay_s`` (fractional, circular: the signals are long against the delays)."""
    spectrum = np.fft.rfft(signal)
    omegas = 2 * np.pi * np.fft.rfftfreq(len(signal), 1 / FS)
    return np.fft.irfft(spectrum * np.exp(-1j * omegas * delay_s), n=len(signal))


def _free_field(sources, mics, n_packets=40, seed=0):
    """Packets (n_packets, n_mics, N) of ``sources`` [(position (3,), RMS at 1 m)] at ``mics`` (m, 3)."""
    rng = np.random.default_rng(seed)
    total = np.zeros((len(mics), n_packets * N))
    for pos, rms in sources:
        s = rng.standard_normal(n_packets * N) * rms
        for i, m in enumerate(mics):
            r = np.linalg.norm(np.asarray(m) - pos)
            total[i] += _delayed(s, r / C) / r
    return total.reshape(len(mics), n_packets, N).transpose(1, 0, 2)


def _store(packets, mics, pairs, store=None):
    """Feed ``packets`` to a ``SourceLevels`` as the likelihood would (one geometry of ``pairs``)."""
    store = store or SourceLevels(FS, C)
    bins = band_bins(N, FS)
    lookups = [SimpleNamespace(pos_a=np.array(mics[a], float), pos_b=np.array(mics[b], float))
               for a, b in pairs]
    for frames in packets:
        power = cross_power_spectra(channel_spectra(frames), np.array(pairs), bins, N)
        store.add(lookups, (bins, N, power))
    return store


MICS = np.array([[0.0, 0.0, 1.0], [0.4, 0.0, 1.2], [2.0, 1.5, 0.8], [-1.0, 2.5, 1.1], [1.0, -1.0, 0.6]])
PAIRS = [(a, b) for a in range(len(MICS)) for b in range(a + 1, len(MICS))]


def test_cross_power_is_the_delayed_cross_covariance():
    rng = np.random.default_rng(3)
    s = rng.standard_normal(40 * N)
    a, b = 0.5 * s, 2.0 * _delayed(s, 7.3 / FS)          # b hears the same sound 7.3 samples later
    frames = np.stack([a, b]).reshape(2, 40, N).transpose(1, 0, 2)
    bins = band_bins(N, FS)
    omegas = 2 * np.pi * FS * bins / N
    total = sum(cross_power_spectra(channel_spectra(f), np.array([[0, 1]]), bins, N)[0] for f in frames) / 40
    at = lambda tau: float(np.real(np.sum(total * np.exp(1j * omegas * tau))))  # noqa: E731
    assert at(7.3 / FS) == pytest.approx(0.5 * 2.0 * np.var(s), rel=0.05)   # rms(a) * rms(b)
    assert abs(at(-20 / FS)) < 0.05 * at(7.3 / FS)                        # elsewhere: nothing


def test_a_source_level_is_its_mean_square_at_one_metre():
    source = np.array([1.2, 0.8, 1.5])
    store = _store(_free_field([(source, 0.1)], MICS), MICS, PAIRS)
    assert store.n_geometries == 1
    level = store.levels([source])[0]
    assert level == pytest.approx(0.01, rel=0.1)                           # 0.1 RMS at 1 m
    assert level_db(level) == pytest.approx(-20.0, abs=0.5)
    away = store.levels([[-0.5, 2.0, 0.3], [2.5, -0.5, 1.9]])
    assert np.all(away < 0.2 * level), away


def test_the_tables_read_what_the_direct_sum_gives():
    source = np.array([1.2, 0.8, 1.5])
    packets = _free_field([(source, 0.1)], MICS, n_packets=8)
    store = _store(packets, MICS, PAIRS)
    bins = band_bins(N, FS)
    omegas = 2 * np.pi * FS * bins / N
    total = sum(cross_power_spectra(channel_spectra(f), np.array(PAIRS), bins, N) for f in packets) / 8
    elsewhere = np.random.default_rng(4).uniform([-1.5, -1.5, 0.0], [3.0, 3.0, 2.5], (20, 3))
    points = np.vstack([source, elsewhere])
    for c in (C, 0.8 * C):                    # the configured speed and the slowest a search may try
        d = np.linalg.norm(points[:, None, :] - MICS[None], axis=2)
        direct = np.median([[np.real(np.sum(total[p] * np.exp(1j * omegas * (d[k, b] - d[k, a]) / c)))
                             * d[k, a] * d[k, b] for p, (a, b) in enumerate(PAIRS)]
                            for k in range(len(points))], axis=1)
        got = store.levels(points, c)
        # a quarter-sample table read linearly: at most 8 % low at Nyquist, measured 2 % (at c) and 4 %
        assert got[0] == pytest.approx(direct[0], rel=0.06)
        np.testing.assert_allclose(got, direct, rtol=0, atol=0.03 * abs(direct).max())


def test_two_sources_six_db_apart_keep_their_levels():
    loud, weak = np.array([1.2, 0.8, 1.5]), np.array([-0.4, 1.9, 0.7])
    store = _store(_free_field([(loud, 0.1), (weak, 0.05)], MICS, n_packets=60), MICS, PAIRS)
    levels = store.levels([loud, weak])
    assert level_db(levels[0]) - level_db(levels[1]) == pytest.approx(6.0, abs=1.5)


def test_geometries_are_summed_while_the_microphones_stay_and_bounded():
    store = SourceLevels(FS, C, max_geometries=2)
    packets = _free_field([(np.array([1.0, 1.0, 1.0]), 0.1)], MICS, n_packets=3)
    _store(packets, MICS, PAIRS, store)
    assert store.n_geometries == 1 and store._geometries[0].n_packets == 3
    for shift in (0.5, 1.0, 1.5):                        # the robot moved: each stop a geometry of its own
        _store(packets[:1], MICS + shift, PAIRS, store)
    assert store.n_geometries == 2                       # the oldest dropped
    store.reset()
    assert store.n_geometries == 0 and np.isnan(store.levels([[0.0, 0.0, 1.0]])).all()
    bins = band_bins(N, FS)
    lookups = [SimpleNamespace(pos_a=MICS[0], pos_b=MICS[1])]
    with pytest.raises(ValueError, match='cross-power of shape'):
        store.add(lookups, (bins, N, np.zeros((2, len(bins)), complex)))
    for bad in ((0.0, C, 64), (FS, -1.0, 64), (FS, C, 0)):
        with pytest.raises(ValueError):
            SourceLevels(*bad)


def test_rank_by_level_puts_only_a_louder_further_source_first():
    entries = ['first', 'mirror', 'further', 'other']     # ambiguity set of 2, 1 further source, 1 other
    assert rank_by_level(entries, [1.0, 1.0, 2.5, 9.0], 2, 1, 2.0) == ['further', 'first', 'mirror', 'other']
    assert rank_by_level(entries, [1.0, 1.0, 1.5, 9.0], 2, 1, 2.0) == entries      # not 2 times louder
    assert rank_by_level(entries, [1.0, 1.0, 0.5, 9.0], 2, 0, 2.0) == entries      # an unconfirmed entry
    assert rank_by_level(entries, [1.0, 1.0, 2.5, 9.0], 2, 1, 0.0) == entries      # lead 0: never
    assert rank_by_level(entries, [-0.1, 1.0, 0.3, 9.0], 2, 1, 2.0)[0] == 'further'  # first holds nothing
    assert rank_by_level(entries, [1.0, 1.0, np.nan, 9.0], 2, 1, 2.0) == entries
    assert rank_by_level([], [], 1, 0, 2.0) == []
    with pytest.raises(ValueError, match='3 levels for 4 entries'):
        rank_by_level(entries, [1.0, 1.0, 2.5], 2, 1, 2.0)
    assert np.isnan(level_db(0.0)) and np.isnan(level_db(np.nan))
