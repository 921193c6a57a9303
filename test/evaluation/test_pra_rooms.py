# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Our room simulator against an independent one (pyroomacoustics, ``bench/pra_rooms.py``).

Skipped when pyroomacoustics is not installed (``python -m pip install pyroomacoustics==0.10.1``; it is in
requirements.txt's test section). Tolerances:

- image paths up to first order (direct sound and the six walls): delays within 1e-7 s (pyroomacoustics
  keeps its images in float32: a few 1e-5 m), gains within 1e-5 relative;
- the rendered responses, band-passed to 300-3000 Hz, over the direct sound and every first-order
  reflection: normalised correlation >= 0.999, energy within 1 %, best alignment within 0.005 samples
  (measured on these scenes: 1.0000, 0.998-0.999, 0.0003 samples; pyroomacoustics' responses pass our
  causal 40 Hz high-pass too: its own is zero-phase at 10 Hz, and the phase of ours would otherwise
  show as a 0.03-sample shift);
- localization on scenes rendered by pyroomacoustics: every scene within 0.1 m, and the mean within
  0.03 m of the mean on the same scenes rendered by ours.
"""

from pathlib import Path
import sys

import numpy as np
import pytest
from scipy import signal as sps

from dynarray_ros.evaluation import scenes
from dynarray_ros.simulation.room_acoustics import HIGHPASS_HZ

pytest.importorskip('pyroomacoustics')
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bench'))

import pra_rooms  # noqa: E402

SEEDS = (0, 1, 2)
FLOORS = (None, 0.5)
BAND_HZ = (300.0, 3000.0)
# pra_rooms' and ours: 7, 14 and 30 were 1.8, 0.22 and 0.29 m off before the refinement searched cells
# beside the clusters (source_refinement.search_fraction); 3 a source 0.6 m from a wall
ACCURACY_SEEDS = (3, 7, 14, 30)


def _our_first_order(room, src, mic):
    """Delays (s) and gains of our direct path and first-order images, sorted by delay."""
    pos, order = room.image_sources(src)
    keep = order <= 1
    pos, order = pos[keep], order[keep]
    floor = pos[:, 2] < 0          # the image across z = 0
    dist = np.linalg.norm(pos - mic, axis=1)
    wall = np.where(floor, room.reflection if room.floor_reflection is None else room.floor_reflection,
                    room.reflection)
    gains = np.where(order == 0, 1.0, wall) / dist
    idx = np.argsort(dist, kind='stable')
    return dist[idx] / room.speed_of_sound, gains[idx]


@pytest.mark.parametrize('floor', FLOORS)
@pytest.mark.parametrize('seed', SEEDS)
def test_direct_and_first_reflection_paths_agree(seed, floor):
    scene = scenes.random_scene(seed)
    ours = scenes.scene_room(scene, floor_reflection=floor)
    theirs = pra_rooms.scene_pra_room(scene, floor_reflection=floor)
    assert theirs.absorption == pytest.approx(ours.absorption)
    src = scene.to_room(scene.source_position)
    for mic in scene.to_room(scene.mic_positions(0)):
        d_ours, g_ours = _our_first_order(ours, src, mic)
        d_pra, g_pra, orders = theirs.paths(src, mic, scene.sample_rate, max_order=1)
        assert len(d_pra) == 7 and sorted(orders) == [0] + [1] * 6
        np.testing.assert_allclose(d_pra, d_ours, atol=1e-7)
        np.testing.assert_allclose(g_pra, g_ours, rtol=1e-5)


def _early(ir, n, sos, highpass=None):
    taps = ir.taps if highpass is None else sps.sosfilt(highpass, ir.taps)
    return sps.sosfiltfilt(sos, taps)[ir.lead:ir.lead + n]


def _subsample_lag(a, b):
    """Lag (samples) of ``b`` behind ``a`` at the peak of their cross-correlation, parabolic."""
    xc = np.correlate(b, a, mode='full')
    k = int(np.argmax(xc))
    y0, y1, y2 = xc[k - 1], xc[k], xc[k + 1]
    return k - (len(a) - 1) + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)


@pytest.mark.parametrize('floor', FLOORS)
@pytest.mark.parametrize('seed', SEEDS)
def test_early_responses_agree(seed, floor):
    scene = scenes.random_scene(seed)
    ours = scenes.scene_room(scene, floor_reflection=floor)
    theirs = pra_rooms.scene_pra_room(scene, floor_reflection=floor)
    src = scene.to_room(scene.source_position)
    sos = sps.butter(4, BAND_HZ, btype='band', fs=scene.sample_rate, output='sos')
    highpass = sps.butter(2, HIGHPASS_HZ, btype='high', fs=scene.sample_rate, output='sos')
    for mic in scene.to_room(scene.mic_positions(0)):
        delays, _, _ = theirs.paths(src, mic, scene.sample_rate, max_order=1)
        n = int(delays[-1] * scene.sample_rate) + 10      # through the last first-order reflection
        a = _early(ours.impulse_response(src, mic, scene.sample_rate), n, sos)
        b = _early(theirs.impulse_response(src, mic, scene.sample_rate), n, sos, highpass)
        assert a @ b / np.sqrt((a @ a) * (b @ b)) >= 0.999
        assert (b @ b) / (a @ a) == pytest.approx(1.0, abs=0.01)
        assert abs(_subsample_lag(a, b)) <= 0.005


@pytest.fixture(scope='module')
def errors():
    ours, theirs = [], []
    for seed in ACCURACY_SEEDS:
        scene = scenes.random_scene(seed)
        ours.append(scenes.localize_scene(scene, scenes.record_scene(scene)).error)
        theirs.append(scenes.localize_scene(scene, pra_rooms.record_pra_scene(scene)).error)
        print('scene %d: 3D error %.3f m in our room, %.3f m in the pyroomacoustics one'
              % (seed, ours[-1], theirs[-1]))
    return np.array(ours), np.array(theirs)


@pytest.mark.slow
def test_accuracy_in_pyroomacoustics_rooms_is_that_in_ours(errors):
    ours, theirs = errors
    assert np.all(theirs <= 0.1), theirs
    assert abs(theirs.mean() - ours.mean()) <= 0.03
