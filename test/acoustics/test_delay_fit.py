# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The delay fit: a source and the microphones' offsets fitted to the peaks of the summed GCC-PHAT tables."""

from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics import delay_fit
from dynarray_ros.acoustics.delay_fit import fit_position
from dynarray_ros.acoustics.floor_reflection import FloorReflection
from dynarray_ros.acoustics.source_refinement import RefinementSettings

C = 343.0
#: table entries per pair: about 1 us apart over a 3-8 m baseline, as the likelihood's are
N_TABLE = 8001
#: width of a synthetic peak, s: a third of a sample at 11025 Hz, like a PHAT main lobe's core
PEAK_WIDTH = 30e-6
SOURCE = np.array([1.0, -0.5, 1.7])
WIRELESS = np.array([[-2.0, 1.5, 0.8], [2.5, 2.0, 1.3]])
ROBOT = np.array([[0.0, 0.15, 1.2], [0.0, -0.15, 1.2]])        # base frame
STOPS = [(-1.5, 1.0, 0.3), (1.5, 1.5, -2.0), (-1.0, -1.5, 1.2), (2.0, -2.0, 2.8)]   # x, y, yaw
PAIRS = [(a, b) for a in range(4) for b in range(a + 1, 4)]


def _stop_mics(stop, robot=ROBOT, wireless=WIRELESS):
    x, y, yaw = stop
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.vstack([robot @ rot.T + [x, y, 0.0], wireless])


def _delay(src, a, b):
    return (np.linalg.norm(src - b) - np.linalg.norm(src - a)) / C


def _store(offsets, sigma, image=0.5):
    """
    A store of the 4 stops: each pair's table a peak at the true direct delay and a weaker one at the
    floor image's, the microphones truly ``offsets`` (4, 3) m (base frame for the robot's) from where the
    store is told they are, each told with ``sigma`` m (a scalar or one per microphone).
    """
    floor = FloorReflection(0.0, C)
    mirror = SOURCE * [1, 1, -1]
    for stop in STOPS:
        told = _stop_mics(stop)
        true = _stop_mics(stop, ROBOT + offsets[:2], WIRELESS + offsets[2:])
        tables = []
        for a, b in PAIRS:
            max_delay = np.linalg.norm(told[b] - told[a]) / C + 1e-3
            t = np.linspace(-max_delay, max_delay, N_TABLE)
            table = np.exp(-0.5 * ((t - _delay(SOURCE, true[a], true[b])) / PEAK_WIDTH) ** 2)
            table += image * np.exp(-0.5 * ((t - _delay(mirror, true[a], true[b])) / PEAK_WIDTH) ** 2)
            lookup = SimpleNamespace(pos_a=told[a].copy(), pos_b=told[b].copy(), max_delay=max_delay,
                                     n_table=N_TABLE)
            tables.append((lookup, table.astype(np.float32)))
        floor.add(tables, (told, np.broadcast_to(np.asarray(sigma, float), (4,))))
    return floor


def _offsets(seed, size=0.01):
    d = np.random.default_rng(seed).standard_normal((4, 3))
    return size * d / np.linalg.norm(d, axis=1, keepdims=True)


def _fit(floor, start, **kw):
    s = RefinementSettings(**kw)
    return fit_position(floor.groups, start, s.fit_window, s.fit_delay_sigma, s.fit_max_shift, 0.0, C,
                        s.image_separation)


def test_exact_microphones_leave_the_point_where_it_is():
    floor = _store(np.zeros((4, 3)), 0.0)
    start = SOURCE + [0.01, -0.01, 0.005]
    fit = _fit(floor, start)
    assert not fit.used
    np.testing.assert_array_equal(fit.position, start)


def test_with_exact_positions_claimed_uncertain_the_fit_finds_the_source():
    floor = _store(np.zeros((4, 3)), 0.01)
    fit = _fit(floor, SOURCE + [0.01, -0.01, 0.005])
    assert fit.used and fit.n_delays >= 30          # 4 stops x 6 pairs, direct and most images
    assert np.linalg.norm(fit.position - SOURCE) < 1e-3


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_wireless_offsets_heard_from_every_stop_are_partly_fitted(seed):
    """
    The wireless microphones 1 cm off and claimed so, the robot's exact: each wireless offset is shared
    by the 4 stops' pairs, so it is partly found; taken as exact (a claim of 0.1 mm) it moves the source
    instead.  Only the offset's components along the paths to the source and to its floor image change a
    delay (the third is the prior's), and a path's length trades against the source's position, so the
    fit halves the error at best (these seeds: 0.52-0.70 of it).
    """
    offsets = _offsets(seed)
    offsets[:2] = 0.0
    start = SOURCE + [0.01, -0.01, 0.005]
    claimed = _fit(_store(offsets, [0.0, 0.0, 0.01, 0.01]), start)
    exact = _fit(_store(offsets, [0.0, 0.0, 1e-4, 1e-4]), start)
    assert claimed.used and exact.used
    err_claimed = np.linalg.norm(claimed.position - SOURCE)
    err_exact = np.linalg.norm(exact.position - SOURCE)
    assert err_claimed < 0.75 * err_exact, (err_claimed, err_exact)
    assert claimed.offsets.shape == (2, 3)          # one per wireless microphone, the robot's fixed
    assert np.linalg.norm(claimed.offsets - offsets[2:], axis=1).max() < 0.01


def test_robot_microphones_get_an_offset_per_stop_and_the_fitted_offsets_are_capped(monkeypatch):
    """2 robot microphones x 4 stops + 2 wireless ones; with a cap of 3, the wireless two come first."""
    fit = _fit(_store(_offsets(0), 0.01), SOURCE + [0.01, -0.01, 0.005])
    assert fit.used and fit.offsets.shape == (10, 3)
    monkeypatch.setattr(delay_fit, 'MAX_FREE_MICROPHONES', 3)
    capped = _fit(_store(_offsets(0), 0.01), SOURCE + [0.01, -0.01, 0.005])
    assert capped.used and capped.offsets.shape == (3, 3)
    wireless_only = _fit(_store(_offsets(0), [0.0, 0.0, 0.01, 0.01]), SOURCE + [0.01, -0.01, 0.005])
    np.testing.assert_allclose(capped.offsets[-2:], wireless_only.offsets, atol=0.003)


def test_a_held_axis_stays_at_the_start():
    """A grid of one layer (the paper's 2D localization): the source's height is not fitted."""
    s = RefinementSettings()
    start = SOURCE + [0.01, -0.01, 0.03]
    fit = fit_position(_store(np.zeros((4, 3)), 0.01).groups, start, s.fit_window, s.fit_delay_sigma,
                       s.fit_max_shift, 0.0, C, s.image_separation, s.image_weight, held_axes=(2,))
    assert fit.used and fit.position[2] == start[2]
    assert np.linalg.norm(fit.position[:2] - SOURCE[:2]) < 0.01


def test_a_fit_beyond_max_shift_or_without_peaks_keeps_the_start():
    offsets = _offsets(0)
    start = SOURCE + [0.01, -0.01, 0.005]
    far = _fit(_store(offsets, 0.01), start, fit_max_shift=1e-4)
    assert not far.used
    np.testing.assert_array_equal(far.position, start)
    # a point far from the source: no pair has a peak within the window of its predicted delay
    lost = _fit(_store(offsets, 0.01), SOURCE + [0.8, 0.5, -0.6])
    assert not lost.used and lost.n_delays == 0


def test_the_store_keeps_each_microphones_claimed_covariance_and_refuses_bad_claims():
    floor = _store(np.zeros((4, 3)), 0.02)
    g = floor.groups[0]
    np.testing.assert_allclose(g.covariance, np.broadcast_to(4e-4 * np.eye(3), (4, 3, 3)))
    tables = [(SimpleNamespace(pos_a=g.mics[0], pos_b=g.mics[1], max_delay=0.01, n_table=11),
               np.zeros(11, np.float32))]
    with pytest.raises(ValueError, match='microphone uncertainties'):
        FloorReflection().add(tables, (g.mics, np.array([0.01, np.nan, 0.01, 0.01])))
    with pytest.raises(ValueError, match='microphone uncertainties'):
        FloorReflection().add(tables, (g.mics, np.zeros((4, 2, 2))))
    exact = FloorReflection()
    exact.add(tables)
    np.testing.assert_array_equal(exact.groups[0].covariance, np.zeros((2, 3, 3)))


@pytest.mark.parametrize('field, value', [('fit_window', -1e-5), ('fit_window', float('nan')),
                                          ('fit_delay_sigma', 0.0), ('fit_delay_sigma', 'wide'),
                                          ('fit_max_shift', -0.1), ('fit_max_shift', 11.0)])
def test_bad_delay_fit_settings_are_refused_by_name(field, value):
    with pytest.raises((ValueError, TypeError), match=field):
        RefinementSettings(**{field: value})
