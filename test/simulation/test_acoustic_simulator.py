# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Physics of the acoustic simulator: delays, 1/r, reverberation time, diffuse coherence, levels."""

import numpy as np
import pytest
from scipy import signal as sps

from dynarray_ros.simulation import acoustic_simulator as sim
from dynarray_ros.simulation import room_acoustics
from dynarray_ros.simulation import source_signals

FS = 11025.0
C = 343.0


def _lowpassed_noise(seconds, seed, cutoff=4000.0):
    """White noise limited to ``cutoff`` Hz, where the fractional-delay interpolator is flat."""
    b, a = sps.butter(6, cutoff / (FS / 2))
    x = sps.lfilter(b, a, np.random.default_rng(seed).standard_normal(int(seconds * FS)))
    return x / np.std(x)


def _delay_samples(x, y, upsample=64):
    """Delay of y relative to x in samples, by zero-padded cross-correlation and a parabolic peak fit."""
    n = 2 * len(x)
    cc = np.fft.irfft(np.fft.rfft(y, n) * np.conj(np.fft.rfft(x, n)), n * upsample)
    k = int(np.argmax(cc))
    m = len(cc)
    y0, y1, y2 = cc[k - 1], cc[k], cc[(k + 1) % m]
    lag = (k if k < m // 2 else k - m) + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return lag / upsample


def test_free_field_delay_is_distance_difference_over_c():
    rng = np.random.default_rng(0)
    src = np.array([0.3, -0.2, 1.1])
    scene = sim.AcousticScene(None, src, FS, _lowpassed_noise(3.0, 1))
    for _ in range(6):
        mics = rng.uniform(-4.0, 4.0, (2, 3))
        x = scene.render(mics, 1.0, 8192)
        d = np.linalg.norm(mics - src, axis=1)
        expected = (d[1] - d[0]) / C * FS
        assert abs(_delay_samples(x[0], x[1]) - expected) < 0.05


def test_amplitude_falls_as_one_over_distance():
    src = np.zeros(3)
    scene = sim.AcousticScene(None, src, FS, _lowpassed_noise(3.0, 2))
    mics = np.array([[0.5, 0.0, 0.0], [0.0, 1.7, 0.3], [-3.1, 2.2, 1.0]])
    x = scene.render(mics, 0.5, 16384)
    r = np.linalg.norm(mics, axis=1)
    rms = np.sqrt(np.mean(x ** 2, axis=1))
    # the source signal is the pressure at 1 m and has unit RMS
    np.testing.assert_allclose(rms * r, 1.0, rtol=0.01)


def test_image_sources_mirror_the_source_in_each_wall():
    room = room_acoustics.ShoeboxRoom([5.0, 4.0, 3.0], 0.4, late_tail=False)
    src = np.array([1.0, 1.5, 1.2])
    pos, order = room.image_sources(src)
    np.testing.assert_allclose(pos[order == 0], [src])
    first = pos[order == 1]
    expected = np.array([[-1.0, 1.5, 1.2], [9.0, 1.5, 1.2], [1.0, -1.5, 1.2], [1.0, 6.5, 1.2],
                         [1.0, 1.5, -1.2], [1.0, 1.5, 4.8]])
    assert len(first) == 6
    for e in expected:
        assert np.min(np.linalg.norm(first - e, axis=1)) < 1e-12
    # the response carries the floor reflection at its delay with amplitude beta / r
    mic = np.array([3.0, 2.0, 1.0])
    ir = room.impulse_response(src, mic, FS)
    r_floor = np.linalg.norm(mic - [1.0, 1.5, -1.2])
    k = int(round(r_floor / C * FS)) + ir.lead
    window = ir.taps[k - 2:k + 3]
    assert np.max(np.abs(window)) == pytest.approx(room.reflection / r_floor, rel=0.35)


@pytest.mark.parametrize('floor', [0.0, 0.5])
def test_floor_reflection_coefficient_scales_only_the_floor_images(floor):
    src, mic = np.array([1.0, 1.5, 1.2]), np.array([3.0, 2.0, 1.0])
    walls = room_acoustics.ShoeboxRoom([5.0, 4.0, 3.0], 0.4, late_tail=False)
    room = room_acoustics.ShoeboxRoom([5.0, 4.0, 3.0], 0.4, late_tail=False, floor_reflection=floor)
    assert room.reflection == walls.reflection          # RT60 still sets the walls
    ir = room.impulse_response(src, mic, FS)

    def peak(image):
        r = np.linalg.norm(mic - image)
        k = int(round(r / C * FS)) + ir.lead
        return np.max(np.abs(ir.taps[k - 2:k + 3])), r

    a_floor, r_floor = peak([1.0, 1.5, -1.2])           # once off the floor
    a_ceil, r_ceil = peak([1.0, 1.5, 4.8])              # once off the ceiling
    assert a_ceil == pytest.approx(room.reflection / r_ceil, rel=0.35)
    if floor == 0.0:
        assert a_floor < 0.2 * room.reflection / r_floor  # only other paths' sinc skirts remain
    else:
        assert a_floor == pytest.approx(floor / r_floor, rel=0.35)
    _, order, n_floor = room._images(src)
    # floor counts: once for z = -s, none for the ceiling's 2 L - s, once for floor-then-ceiling s + 2 L
    pos = room.image_sources(src)[0]
    np.testing.assert_array_equal(n_floor[np.all(np.isclose(pos, [1.0, 1.5, -1.2]), axis=1)], [1])
    np.testing.assert_array_equal(n_floor[np.all(np.isclose(pos, [1.0, 1.5, 4.8]), axis=1)], [0])
    np.testing.assert_array_equal(n_floor[np.all(np.isclose(pos, [1.0, 1.5, 7.2]), axis=1)], [1])
    assert np.all(n_floor <= order)
    with pytest.raises(ValueError, match='floor_reflection'):
        room_acoustics.ShoeboxRoom([5.0, 4.0, 3.0], 0.4, floor_reflection=1.5)


def test_cardioid_microphones_weight_each_path_by_its_arrival_direction():
    src, mic = np.array([1.0, 2.0, 1.5]), np.array([3.0, 2.0, 1.5])
    facing = np.array([-1.0, 0.0, 0.0])                  # towards the source
    omni = room_acoustics.ShoeboxRoom([5.0, 4.0, 3.0], 0.4)
    card = room_acoustics.ShoeboxRoom([5.0, 4.0, 3.0], 0.4, mic_orientation=lambda m: facing)
    h_omni, h_card = omni.impulse_response(src, mic, FS), card.impulse_response(src, mic, FS)

    def peak(ir, image):
        k = int(round(np.linalg.norm(mic - image) / C * FS)) + ir.lead
        return np.max(np.abs(ir.taps[k - 2:k + 3]))

    # direct path from the front: gain 1; the east wall's image (x = 2 L - s) from behind: gain 0
    assert peak(h_card, src) == pytest.approx(peak(h_omni, src), rel=0.02)
    behind = np.array([9.0, 2.0, 1.5])
    assert peak(h_card, behind) < 0.25 * peak(h_omni, behind)
    # the floor image arrives 45-60 deg off axis: (1 + cos) / 2 of the omni gain, within the sinc skirts
    floor = np.array([1.0, 2.0, -1.5])
    u = (floor - mic) / np.linalg.norm(floor - mic)
    assert peak(h_card, floor) == pytest.approx(0.5 * (1 + u @ facing) * peak(h_omni, floor), rel=0.3)
    # the late tail stays, at the level the weighted early part sets
    tail = slice(int(0.3 * FS), int(0.4 * FS))
    assert 0.05 < np.std(h_card.taps[tail]) / np.std(h_omni.taps[tail]) < 1.0
    np.testing.assert_allclose(card.reference_impulse_response(src, mic, FS).taps, h_card.taps, atol=1e-9)


@pytest.mark.parametrize('rt60', [0.3, 0.4, 0.5])
def test_measured_rt60_matches_parameter(rt60):
    rng = np.random.default_rng(int(rt60 * 100))
    for _ in range(2):
        dims = rng.uniform([5.0, 5.0, 2.7], [8.0, 8.0, 3.3])
        room = room_acoustics.ShoeboxRoom(dims, rt60, seed=int(rng.integers(1000)))
        src = rng.uniform(0.5, dims - 0.5)
        mic = rng.uniform(0.5, dims - 0.5)
        ir = room.impulse_response(src, mic, FS)
        assert len(ir.taps) <= room.rir_length(FS)
        assert room_acoustics.schroeder_rt60(ir.taps, FS) == pytest.approx(rt60, rel=0.15)


def test_eyring_and_sabine_absorption_formulas():
    dims = np.array([6.0, 5.0, 3.0])
    v, s = 90.0, 2 * (30.0 + 18.0 + 15.0)
    sab = room_acoustics.ShoeboxRoom(dims, 0.4, absorption_model='sabine')
    eyr = room_acoustics.ShoeboxRoom(dims, 0.4, absorption_model='eyring')
    assert sab.absorption == pytest.approx(0.161 * v / (s * 0.4), rel=1e-3)
    assert eyr.absorption == pytest.approx(1 - np.exp(-0.161 * v / (s * 0.4)), rel=1e-3)
    # a longer reverberation time means less absorption
    assert room_acoustics.ShoeboxRoom(dims, 0.6).absorption < room_acoustics.ShoeboxRoom(dims, 0.3).absorption


def test_consecutive_packets_continue_seamlessly():
    room = room_acoustics.ShoeboxRoom([6.0, 5.0, 3.0], 0.4, seed=3)
    scene = sim.AcousticScene(room, [2.0, 2.0, 1.5], FS, source_signals.source_signal('speech', 3.0, FS, 1),
                              ambient_noise_db=-20.0, ego_noise_db=-10.0, sensor_noise_db=-40.0, seed=5)
    mics = np.array([[3.0, 3.0, 1.2], [3.3, 3.0, 1.2], [4.0, 1.0, 0.5]])
    ego = [3.1, 3.0, 0.4]
    n = 2048
    whole = scene.render(mics, 2.5, 4 * n, ego_noise_position=ego)   # crosses the 3 s loop of the source
    parts = np.concatenate([scene.render(mics, 2.5 + i * n / FS, n, ego_noise_position=ego)
                            for i in range(4)], axis=1)
    assert np.max(np.abs(whole)) > 0.1
    np.testing.assert_allclose(parts, whole, rtol=0, atol=1e-9)


@pytest.mark.parametrize('d', [0.1, 0.3])
def test_diffuse_noise_coherence_is_sinc(d):
    scene = sim.AcousticScene(None, [0.0, 0.0, 1.0], FS, np.ones(10), ambient_noise_db=0.0,
                              ambient_spectrum='white', seed=7)
    direction = np.array([0.6, 0.0, 0.8])
    mics = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0] + d * direction])
    x = scene.render_components(mics, 0.0, int(12 * FS), include=('ambient',))['ambient']
    f, pxy = sps.csd(x[0], x[1], FS, nperseg=256)
    _, pxx = sps.welch(x[0], FS, nperseg=256)
    _, pyy = sps.welch(x[1], FS, nperseg=256)
    coherence = np.real(pxy) / np.sqrt(pxx * pyy)
    model = np.sinc(2 * f * d / C)   # sin(k d) / (k d)
    band = (f > 50) & (f < 5000)
    assert np.sqrt(np.mean((coherence[band] - model[band]) ** 2)) < 0.06
    # the diffuse field has the requested level (0 dB = unit power)
    np.testing.assert_allclose(np.mean(x ** 2, axis=1), 1.0, rtol=0.06)


def test_noise_levels_and_snr_calibration():
    room = room_acoustics.ShoeboxRoom([6.0, 6.0, 3.0], 0.35, seed=1)
    scene = sim.AcousticScene(room, [1.5, 4.0, 1.3], FS, source_signals.source_signal('radio', 4.0, FS, 2),
                              ambient_noise_db=-20.0, ego_noise_db=-15.0, sensor_noise_db=-45.0, seed=2)
    mics = np.array([[4.0, 2.0, 1.2], [4.0, 2.3, 1.2], [2.5, 1.0, 0.8], [5.0, 4.5, 1.5]])
    ego = np.array([4.2, 2.15, 0.4])
    comps = scene.render_components(mics, 0.0, int(4 * FS), ego_noise_position=ego)
    power = {k: np.mean(v ** 2, axis=1) for k, v in comps.items()}
    np.testing.assert_allclose(10 * np.log10(power['ambient']), -20.0, atol=0.5)
    np.testing.assert_allclose(10 * np.log10(power['sensor']), -45.0, atol=0.2)
    # ego-noise is a point source: louder at the robot microphones next to it (the reverberant part of
    # it reaches every microphone alike)
    assert np.all(power['ego'][:2] > 2 * power['ego'][2:])
    offset = scene.set_noise_for_snr(mics, 10.0, ego_noise_position=ego)
    assert scene.ambient_noise_db == pytest.approx(-20.0 + offset)
    comps = scene.render_components(mics, 0.0, int(4 * FS), ego_noise_position=ego)
    noise = sum(np.mean(v ** 2, axis=1) for k, v in comps.items() if k != 'source')
    snr = 10 * np.log10(np.mean(comps['source'] ** 2, axis=1) / noise)
    assert abs(np.mean(snr) - 10.0) < 1.0


def test_source_signals_are_broadband_and_shaped_like_their_kind():
    for kind in source_signals.SIGNAL_KINDS:
        a = source_signals.source_signal(kind, 4.0, FS, np.random.default_rng(11))
        b = source_signals.source_signal(kind, 4.0, FS, np.random.default_rng(11))
        np.testing.assert_array_equal(a, b)
        assert a.shape == (int(4 * FS),)
        assert np.sqrt(np.mean(a ** 2)) == pytest.approx(1.0)
        f, p = sps.welch(a, FS, nperseg=1024)
        assert np.sum(p[f > 1000]) > 0.02 * np.sum(p), kind           # broadband, not a hum
    speech = source_signals.source_signal('speech', 10.0, FS, 3)
    music = source_signals.source_signal('music', 10.0, FS, 3)

    def frame_db(x):
        e = np.mean(x[:len(x) // 256 * 256].reshape(-1, 256) ** 2, axis=1)
        return 10 * np.log10(e / np.mean(e) + 1e-12)
    # speech pauses between words, music plays on
    assert np.mean(frame_db(speech) < -30) > 0.05
    assert np.mean(frame_db(music) < -30) < 0.02
    # syllabic amplitude modulation: above the phrase rhythm (< 2 Hz) the envelope's spectrum peaks at
    # the syllable rate
    env = np.sqrt(np.mean(speech[:len(speech) // 110 * 110].reshape(-1, 110) ** 2, axis=1))  # 100 Hz
    fe, pe = sps.welch(env - env.mean(), 100.0, nperseg=256)
    above = fe >= 2.0
    assert 2.5 <= fe[above][np.argmax(pe[above])] <= 7.0


def test_perturb_positions_has_the_requested_spread():
    p = np.zeros((20000, 3))
    q = sim.perturb_positions(p, 0.02, np.random.default_rng(0))
    assert np.std(q) == pytest.approx(0.02, rel=0.03)
    np.testing.assert_array_equal(sim.perturb_positions(p[:3], [0.0, 0.0, 0.0], 1), p[:3])


def test_bad_input_is_rejected_with_a_clear_message():
    with pytest.raises(ValueError, match='unknown signal kind'):
        source_signals.source_signal('opera', 1.0, FS, 0)
    with pytest.raises(ValueError, match='dimensions'):
        room_acoustics.ShoeboxRoom([5.0, -1.0, 3.0], 0.4)
    with pytest.raises(ValueError, match='too short'):
        room_acoustics.ShoeboxRoom([5.0, 5.0, 3.0], 0.01, absorption_model='sabine')
    room = room_acoustics.ShoeboxRoom([5.0, 5.0, 3.0], 0.4)
    with pytest.raises(ValueError, match='outside the room'):
        sim.AcousticScene(room, [6.0, 1.0, 1.0], FS, np.ones(100))
    scene = sim.AcousticScene(room, [1.0, 1.0, 1.0], FS, np.ones(100))
    with pytest.raises(ValueError, match='mic_positions'):
        scene.render(np.zeros((2, 2)), 0.0, 100)
    with pytest.raises(ValueError, match='at least one noise'):
        scene.set_noise_for_snr(np.ones((2, 3)), 10.0)
