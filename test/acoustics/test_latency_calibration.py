# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Latency calibration: simulated receiver latencies (fractional samples) recovered to 0.05 ms."""

import numpy as np
import pytest

from dynarray_ros.acoustics.latency_calibration import estimate_latencies, MIN_PEAK_ENERGY, packet_delays
from dynarray_ros.simulation.acoustic_simulator import AcousticScene
from dynarray_ros.simulation.channel_latency import delay_rows
from dynarray_ros.simulation.room_acoustics import ShoeboxRoom

FS = 11025.0
C = 343.0
NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b', 'wireless_c']
MICS = np.array([[0.0, 0.15, 1.2], [0.0, -0.15, 1.2], [1.5, 1.0, 0.8], [-1.0, 2.0, 0.5], [2.0, -1.2, 1.1]])
SOURCE = np.array([0.25, 0.0, 1.0])       # a loudspeaker on the robot
# non-integer sample latencies (3.37 ms = 37.15 samples, ...); robot_right has none
LATENCIES = {'wireless_a': 0.00337, 'wireless_b': 0.001831, 'wireless_c': 0.004509}


def recording(room=None, seconds=3.0, seed=0, shift=(0.0, 0.0, 0.0)):
    """(n_mics, n) white noise from SOURCE with the receivers' LATENCIES (everything moved by shift, m)."""
    rng = np.random.default_rng(seed)
    scene = AcousticScene(room, SOURCE + shift, FS, rng.standard_normal(int(FS * 10)), sensor_noise_db=-30,
                          speed_of_sound=C, seed=seed)
    x = scene.render(MICS + shift, 0.0, int(FS * seconds))
    return delay_rows(x, [LATENCIES.get(n, 0.0) for n in NAMES], FS)


@pytest.mark.parametrize('reverberant', [False, True])
def test_simulated_latencies_are_recovered_to_50_us(reverberant):
    # free field, and a room (RT60 0.4 s) with the array 4 m from two walls
    room = ShoeboxRoom([8.0, 7.0, 3.0], 0.4, max_images=500, speed_of_sound=C) if reverberant else None
    x = recording(room, shift=(4.0, 4.0, 0.0) if reverberant else (0.0, 0.0, 0.0))
    est = estimate_latencies(x, FS, NAMES, MICS, SOURCE, 'robot_left', C, 2048)
    assert set(est) == set(NAMES[1:])
    for name, e in est.items():
        error_ms = (e.latency - LATENCIES.get(name, 0.0)) * 1e3
        assert abs(error_ms) <= 0.05, (name, error_ms)
        assert e.n_packets == 16 and e.spread < 0.05e-3


def test_a_reference_with_a_known_latency_offsets_every_estimate():
    est = estimate_latencies(recording(), FS, NAMES, MICS, SOURCE, 'wireless_a', C, 2048, max_latency=0.01,
                             known_latencies={'wireless_a': LATENCIES['wireless_a']})
    assert est['robot_left'].latency == pytest.approx(0.0, abs=0.05e-3)
    assert est['wireless_c'].latency == pytest.approx(LATENCIES['wireless_c'], abs=0.05e-3)


def test_silent_packets_are_left_out():
    x = recording()
    x[:, :2048 * 4] = 0.0                   # the loudspeaker started late
    delays = packet_delays(x[:, :2048], FS, 0, np.full(len(NAMES), 0.02))
    assert delays[0] == 0 and np.all(np.isnan(delays[1:]))
    est = estimate_latencies(x, FS, NAMES, MICS, SOURCE, 'robot_left', C, 2048)
    assert all(e.n_packets == 12 for e in est.values())
    assert MIN_PEAK_ENERGY > 0


def test_bad_input_is_refused():
    x = np.zeros((len(NAMES), 4096))
    with pytest.raises(ValueError, match='reference'):
        estimate_latencies(x, FS, NAMES, MICS, SOURCE, 'nobody', C, 2048)
    with pytest.raises(ValueError, match='fewer than one packet'):
        estimate_latencies(x[:, :100], FS, NAMES, MICS, SOURCE, 'robot_left', C, 2048)
    with pytest.raises(ValueError, match='do not match'):
        estimate_latencies(x[:3], FS, NAMES, MICS, SOURCE, 'robot_left', C, 2048)
