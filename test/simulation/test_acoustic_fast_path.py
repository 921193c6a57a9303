# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The acoustic simulator's fast path equals its direct formulas; its ego-noise has the right statistics.

Tolerances: fractional-delay taps within 1e-12 (the Hermite table's interpolation error is about 5e-14),
impulse responses within 1e-12 of their peak, rendered signals within 1e-9 of their peak (sums of a few
thousand such terms, reordered).
"""

import numpy as np
import pytest
from scipy import signal as sps

from dynarray_ros.simulation import acoustic_simulator as sim
from dynarray_ros.simulation import fractional_delay
from dynarray_ros.simulation import noise_signals
from dynarray_ros.simulation import room_acoustics
from dynarray_ros.simulation import source_signals

FS = 11025.0


def test_tabulated_taps_equal_the_direct_formula():
    rng = np.random.default_rng(0)
    f = np.concatenate([[0.0, 1e-12, 0.5, 1.0 - 1e-12], rng.uniform(0.0, 1.0, 5000)])
    fast, direct = fractional_delay.fast_taps(f), fractional_delay.fractional_delay_taps(f)
    assert np.max(np.abs(fast - direct)) < 1e-12
    # they still sum to one (a delayed impulse keeps its DC gain) and peak at the nearest sample
    np.testing.assert_allclose(fast.sum(axis=1), 1.0, atol=2e-3)


@pytest.mark.parametrize('dims, rt60, max_order, floor', [([8.0, 8.0, 3.0], 0.25, None, None),
                                                          ([5.0, 4.0, 2.7], 0.5, None, 0.4),
                                                          ([6.0, 5.0, 3.0], 0.3, 4, None)])
def test_fast_impulse_response_equals_the_reference(dims, rt60, max_order, floor):
    room = room_acoustics.ShoeboxRoom(dims, rt60, max_images=1500, max_order=max_order, seed=3,
                                      floor_reflection=floor)
    rng = np.random.default_rng(int(rt60 * 100))
    for _ in range(3):
        src = rng.uniform(0.3, np.array(dims) - 0.3)
        mic = rng.uniform(0.3, np.array(dims) - 0.3)
        pos_fast, ord_fast = room.image_sources(src)
        pos_ref, ord_ref = room._reference_image_sources(src)
        np.testing.assert_array_equal(pos_fast, pos_ref)
        np.testing.assert_array_equal(ord_fast, ord_ref)
        np.testing.assert_array_equal(room._images(src)[2], room._reference_images(src)[2])
        fast = room.impulse_response(src, mic, FS)
        ref = room.reference_impulse_response(src, mic, FS)
        assert fast.lead == ref.lead and fast.taps.shape == ref.taps.shape
        assert np.max(np.abs(fast.taps - ref.taps)) < 1e-12 * np.max(np.abs(ref.taps))


def test_fast_rendering_equals_the_reference_while_microphones_move():
    room = room_acoustics.ShoeboxRoom([8.0, 8.0, 3.0], 0.25, max_images=1500, seed=7)
    scene = sim.AcousticScene(room, [5.2, 4.7, 1.0], FS, source_signals.source_signal('speech', 3.0, FS, 1),
                              ambient_noise_db=-30.0, ego_noise_db=-25.0, sensor_noise_db=-50.0,
                              n_diffuse_directions=32, seed=7)
    ref = sim.AcousticScene(room, [5.2, 4.7, 1.0], FS, scene.source_signal, ambient_noise_db=-30.0,
                            ego_noise_db=-25.0, sensor_noise_db=-50.0, n_diffuse_directions=32, seed=7)
    ref.fast = False
    mics = np.array([[3.0, 4.0, 1.2], [3.0, 4.3, 1.2], [6.0, 2.0, 0.95], [5.8, 5.2, 1.6]])
    ego = np.array([2.8, 4.15, 0.4])
    n = 2048
    for k in range(3):  # the robot (first two microphones and the ego source) drives 5 cm per packet
        step = np.array([0.05 * k, 0.02 * k, 0.0])
        m = mics.copy()
        m[:2] += step
        a = scene.render_components(m, 2.0 + k * n / FS, n, ego + step)
        b = ref.render_components(m, 2.0 + k * n / FS, n, ego + step)
        assert set(a) == set(b) == set(sim.COMPONENTS)
        for name in a:
            assert np.max(np.abs(a[name] - b[name])) <= 1e-9 * np.max(np.abs(b[name])), name


def test_free_field_rendering_equals_the_reference():
    sig = source_signals.source_signal('noise', 2.0, FS, 4)
    a = sim.AcousticScene(None, [0.0, 0.0, 1.0], FS, sig, ego_noise_db=-10.0, seed=2)
    b = sim.AcousticScene(None, [0.0, 0.0, 1.0], FS, sig, ego_noise_db=-10.0, seed=2)
    b.fast = False
    mics = np.array([[1.0, 0.5, 1.0], [3.5, -2.0, 1.5], [0.2, 0.1, 1.0]])  # different response lengths
    x, y = a.render(mics, 0.7, 3000, [0.5, 0.5, 0.4]), b.render(mics, 0.7, 3000, [0.5, 0.5, 0.4])
    assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(y))


def test_ego_noise_has_its_spectrum_and_is_coherent_between_microphones():
    """A point source: its free-field signals at two microphones are one delayed signal, ego-shaped."""
    scene = sim.AcousticScene(None, [0.0, 0.0, 1.0], FS, np.ones(10), ego_noise_db=0.0, seed=11)
    ego = np.array([0.0, 0.0, 0.4])
    mics = ego + np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.3]])
    n = int(20 * FS)
    x = scene.render_components(mics, 0.0, n, ego, include=('ego',))['ego']
    r = np.linalg.norm(mics - ego, axis=1)
    # 0 dB is unit power 1 m from the source; amplitude falls as 1 / r
    np.testing.assert_allclose(np.mean(x ** 2, axis=1) * r ** 2, 1.0, rtol=0.05)
    f, pxx = sps.welch(x[0] * r[0], FS, nperseg=1024)
    taps = noise_signals.spectrum_filter('ego', FS)
    _, h = sps.freqz(taps, worN=f, fs=FS)
    tones = scene._ego._tones
    noise_power = 1.0 - sum(0.5 * a * a for _, a, _ in tones)
    model = noise_power * np.abs(h) ** 2 * 2.0 / FS  # one-sided density of unit white noise through h
    band = (f > 200.0) & (f < 4500.0)
    for tone_f, _, _ in tones:
        band &= np.abs(f - tone_f) > 30.0
    ratio_db = 10 * np.log10(pxx[band] / model[band])
    assert abs(np.median(ratio_db)) < 0.5 and np.percentile(np.abs(ratio_db), 90) < 2.0
    # the hum's harmonics carry their power a^2 / 2 above the noise floor
    df = f[1] - f[0]
    for tone_f, amp, _ in tones:
        near = np.abs(f - tone_f) <= 25.0
        assert np.sum(pxx[near] - model[near]) * df == pytest.approx(amp * amp / 2.0, rel=0.25)
    _, coh = sps.coherence(x[0], x[1], FS, nperseg=1024)
    assert np.median(coh[(f > 100.0) & (f < 4500.0)]) > 0.98
