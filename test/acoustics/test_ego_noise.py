# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The robot's ego-noise: its known delays on pairs of robot microphones, and their notch in the tables."""

import copy

import numpy as np
import pytest
import yaml

from dynarray_ros.acoustics.ego_noise import EgoNoise, EgoNoiseNotch, prominence
from dynarray_ros.acoustics.source_localization import ego_noise_of, SourceLocalizer
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.core.array_config import default_array_file, parse_array_config
from dynarray_ros.core.spatial_grid import GridSpec

FS = 11025.0
C = 343.0
N = 2048
ROBOT = {'robot_left': (0.0, 0.15, 1.2), 'robot_right': (0.0, -0.15, 1.2)}
DOC = yaml.safe_load(default_array_file().read_text(encoding='utf-8'))


def test_a_fan_behind_the_pair_has_one_zero_delay_and_an_offset_one_two():
    assert list(EgoNoise(ROBOT, [[-0.2, 0.0, 0.4]]).lags(C)) == [('robot_left', 'robot_right')]
    # equidistant from both microphones, and so is its floor image: one delay, 0
    np.testing.assert_array_equal(EgoNoise(ROBOT, [[-0.2, 0.0, 0.4]]).lags(C)[('robot_left', 'robot_right')],
                                  [0.0])
    e = np.array([-0.2, 0.1, 0.4])
    lags = EgoNoise(ROBOT, e).lags(C)[('robot_left', 'robot_right')]
    a, b = np.array(ROBOT['robot_left']), np.array(ROBOT['robot_right'])
    direct = (np.linalg.norm(e - b) - np.linalg.norm(e - a)) / C
    image = e * [1, 1, -1]
    mirrored = (np.linalg.norm(image - b) - np.linalg.norm(image - a)) / C
    np.testing.assert_allclose(sorted(lags), sorted([direct, mirrored]), atol=1e-9)
    assert direct > 0                     # nearer the left microphone: it hears the fan first


def test_no_sources_or_a_single_robot_microphone_give_no_delays():
    assert EgoNoise(ROBOT, np.zeros((0, 3))).lags(C) == {}
    assert EgoNoise({'robot_left': (0, 0.15, 1.2)}, [[-0.2, 0, 0.4]]).lags(C) == {}
    with pytest.raises(ValueError, match='ego-noise sources'):
        EgoNoise(ROBOT, [[0.0, np.nan, 0.4]])
    with pytest.raises(ValueError, match='speed_of_sound'):
        EgoNoise(ROBOT, [[0.0, 0.0, 0.4]]).lags(0.0)


def test_the_notch_sets_the_entries_near_the_delay_to_the_median_and_nothing_else():
    notch = EgoNoiseNotch({('b', 'a'): [1e-4]}, 2.0 / FS)
    # keys are oriented by id: the delay of (b, a) is minus that of (a, b)
    assert list(notch.lags) == [('a', 'b')] and notch.lags[('a', 'b')][0] == pytest.approx(-1e-4)
    max_delay, n = 1e-3, 2001
    taus = np.linspace(-max_delay, max_delay, n)
    table = np.cos(taus * 5e3).astype(np.float32)
    before = table.copy()
    rows = notch.rows([('x', 'y'), ('a', 'b')])
    assert [(p, k) for p, k, _ in rows] == [(1, ('a', 'b'))]
    tables = [np.zeros(n, np.float32), table]
    notch.apply(tables, [(max_delay, n), (max_delay, n)], rows)
    inside = np.abs(taus + 1e-4) <= 2.0 / FS + 1e-12
    assert inside.sum() > 10
    np.testing.assert_array_equal(table[inside], np.median(before))
    np.testing.assert_array_equal(table[~inside], before[~inside])
    assert notch.n_notched == 1
    with pytest.raises(ValueError, match='half_width'):
        EgoNoiseNotch({}, 0.0)


def _fan_and_source(source_lag):
    """Two channels: a loud common (zero-delay) noise and a quieter source ``source_lag`` samples later."""
    rng = np.random.default_rng(3)
    fan = rng.standard_normal(N + 64)
    src = rng.standard_normal(N + 64)
    a = 2.0 * fan[32:32 + N] + src[32:32 + N]
    b = 2.0 * fan[32:32 + N] + src[32 - source_lag:32 - source_lag + N]
    return np.stack([a, b])


@pytest.mark.parametrize('notch', [0.0, 1.0])
def test_the_likelihood_of_a_robot_pair_loses_the_fan_peak_and_keeps_the_source(notch):
    grid = GridSpec(np.array([-2.0, -2.0, 1.2]), np.array([2.0, 2.0, 1.2]), 0.1)
    lags = EgoNoise(ROBOT, [[-0.2, 0.0, 0.4]]).lags(C)
    lik = SpatialLikelihood(grid, FS, C, LikelihoodSettings(ego_notch=notch), ego_lags=lags)
    assert (lik.ego_notch is None) == (notch == 0.0)
    pos = np.array([ROBOT['robot_left'], ROBOT['robot_right']])
    lik.compute(_fan_and_source(5), ['robot_left', 'robot_right'], pos)
    entry, table = lik.last_pair_tables[0]
    taus = np.linspace(-entry.max_delay, entry.max_delay, entry.n_table) * FS
    peak = taus[np.argmax(table)]
    if notch:
        assert peak == pytest.approx(5.0, abs=0.3)
        assert np.ptp(table[np.abs(taus) <= 1.0]) == 0.0
    else:
        assert abs(peak) < 0.3            # the fan's peak wins


def test_other_pairs_are_not_notched():
    grid = GridSpec(np.array([-2.0, -2.0, 1.2]), np.array([2.0, 2.0, 1.2]), 0.1)
    lags = {('robot_left', 'robot_right'): [0.0]}
    lik = SpatialLikelihood(grid, FS, C, LikelihoodSettings(), ego_lags=lags)
    pos = np.array([ROBOT['robot_left'], ROBOT['robot_right']])
    lik.compute(_fan_and_source(5), ['robot_left', 'wireless_a'], pos)
    entry, table = lik.last_pair_tables[0]
    taus = np.linspace(-entry.max_delay, entry.max_delay, entry.n_table) * FS
    assert abs(taus[np.argmax(table)]) < 0.3


def test_the_localizer_takes_the_array_files_ego_noise():
    config = parse_array_config(copy.deepcopy(DOC))
    assert len(config.ego_noise) == 1
    loc = SourceLocalizer.from_config(config)
    assert loc.likelihood.ego_notch is not None
    np.testing.assert_array_equal(loc.likelihood.ego_notch.lags[('robot_left', 'robot_right')], [0.0])
    width = LikelihoodSettings().ego_notch / config.sample_rate
    assert loc.likelihood.ego_notch.half_width == pytest.approx(width)
    off = SourceLocalizer.from_config(config, tuning={'likelihood': {'ego_notch': 0.0}})
    assert off.likelihood.ego_notch is None
    doc = copy.deepcopy(DOC)
    del doc['ego_noise']
    assert ego_noise_of(parse_array_config(doc)) is None
    assert SourceLocalizer.from_config(parse_array_config(doc)).likelihood.ego_notch is None
    with pytest.raises(TypeError, match='ego_noise'):
        SourceLocalizer(config.grid, FS, ego_noise={'robot_left': (0, 0, 1)})


@pytest.mark.parametrize('mixed', [False, True])
def test_a_packet_with_a_wireless_pair_is_notched_only_when_asked(mixed):
    grid = GridSpec(np.array([-2.0, -2.0, 1.2]), np.array([2.0, 2.0, 1.2]), 0.1)
    lags = EgoNoise(ROBOT, [[-0.2, 0.0, 0.4]]).lags(C)
    lik = SpatialLikelihood(grid, FS, C, LikelihoodSettings(ego_notch_mixed=mixed), ego_lags=lags)
    pos = np.array([ROBOT['robot_left'], ROBOT['robot_right'], (1.5, 1.0, 0.5)])
    frames = np.vstack([_fan_and_source(5), np.random.default_rng(4).standard_normal((1, N))])
    lik.compute(frames, ['robot_left', 'robot_right', 'wireless_a'], pos)
    robot = ('robot_left', 'robot_right')
    (entry, table), = [t for t, k in zip(lik.last_pair_tables, lik.last_pair_ids) if k == robot]
    taus = np.linspace(-entry.max_delay, entry.max_delay, entry.n_table) * FS
    assert (abs(taus[np.argmax(table)]) < 0.3) == (not mixed)


def test_prominence_is_the_peak_in_the_notch_over_the_peak_anywhere_above_the_median():
    table = np.zeros(100)
    table[40:45] = [0.1, 0.3, 1.0, 0.3, 0.1]
    assert prominence(table, [slice(38, 47)], 0.0) == 1.0
    assert prominence(table, [slice(0, 10), slice(60, 70)], 0.0) == 0.0
    table[5] = 0.25
    assert prominence(table, [slice(0, 10)], 0.0) == pytest.approx(0.25)
    assert prominence(np.full(50, 0.2), [slice(0, 5)], 0.2) == 0.0        # nothing above the background


def _peaked(n, at):
    table = np.full(n, 0.05, np.float32)
    table[at - 2:at + 3] = [0.2, 0.6, 1.0, 0.6, 0.2]
    return table


def test_the_notch_follows_whether_the_ego_noise_is_heard():
    """A fan peak at the ego delay packet after packet is notched; once only a source elsewhere is heard,
    the mean prominence falls below audible_share within a few packets and the tables are left alone."""
    max_delay, n = 1e-3, 2001
    notch = EgoNoiseNotch({('a', 'b'): [0.0]}, 2.0 / FS, audible_share=0.65, memory=4)
    rows = notch.rows([('a', 'b')])
    for _ in range(3):                                   # the fan: its peak is the table's
        table = _peaked(n, n // 2)
        notch.apply([table], [(max_delay, n)], rows)
        assert table[n // 2] == pytest.approx(0.05)
    assert (notch.n_notched, notch.n_inaudible) == (3, 0)
    assert notch.prominence[('a', 'b')] == pytest.approx(1.0)
    notched = []
    for _ in range(8):                                   # the fan stopped: a source beyond the notch
        table = _peaked(n, n // 2 + 300)
        before = notch.n_notched
        notch.apply([table], [(max_delay, n)], rows)
        notched.append(notch.n_notched > before)
        assert table[n // 2 + 300] == 1.0
    # the mean of the first 4 packets, then exponential over 4: 1 -> 0.75 -> 0.56: notched once more
    assert notched == [True] + [False] * 7
    assert notch.n_inaudible == 7 and notch.prominence[('a', 'b')] < 0.65
    assert notch.report() == f"a-b {notch.prominence[('a', 'b')]:.2f} not heard, not notched"
    assert EgoNoiseNotch({('a', 'b'): [0.0]}, 1e-4).report().startswith('not measured yet')
    with pytest.raises(ValueError, match='audible_share'):
        EgoNoiseNotch({}, 1e-4, audible_share=1.5)
    with pytest.raises(ValueError, match='memory'):
        EgoNoiseNotch({}, 1e-4, memory=0.5)
    for bad in ({'ego_audible': -0.1}, {'ego_audible': float('nan')}, {'ego_audible_packets': 0.0}):
        with pytest.raises(ValueError, match='ego_audible'):
            LikelihoodSettings(**bad)


def test_a_source_at_the_ego_delay_without_a_fan_keeps_its_evidence():
    """With ego_audible, without a fan the first packets set the mean low; a source then lying at the
    ego-noise delay (the pair's broadside) for a few packets does not switch the notch on: the likelihood
    keeps its peak.  By default (ego_audible 0) the same packets are notched."""
    grid = GridSpec(np.array([-2.0, -2.0, 1.2]), np.array([2.0, 2.0, 1.2]), 0.1)
    lags = EgoNoise(ROBOT, [[-0.2, 0.0, 0.4]]).lags(C)
    lik = SpatialLikelihood(grid, FS, C, LikelihoodSettings(ego_audible=0.65), ego_lags=lags)
    pos = np.array([ROBOT['robot_left'], ROBOT['robot_right']])
    rng = np.random.default_rng(5)
    for _ in range(10):                                   # a source 5 samples off broadside, no fan
        src = rng.standard_normal(N + 64)
        lik.compute(np.stack([src[32:32 + N], src[27:27 + N]]), ['robot_left', 'robot_right'], pos)
    for _ in range(5):                                    # the source at broadside (delay 0)
        src = rng.standard_normal(N)
        lik.compute(np.stack([src, src + 0.3 * rng.standard_normal(N)]), ['robot_left', 'robot_right'], pos)
        entry, table = lik.last_pair_tables[0]
        taus = np.linspace(-entry.max_delay, entry.max_delay, entry.n_table) * FS
        assert abs(taus[np.argmax(table)]) < 0.3
    assert lik.ego_notch.n_notched == 0 and lik.ego_notch.n_inaudible == 15
    always = SpatialLikelihood(grid, FS, C, LikelihoodSettings(), ego_lags=lags)
    always.compute(np.stack([src, src + 0.3 * rng.standard_normal(N)]), ['robot_left', 'robot_right'], pos)
    assert always.ego_notch.n_notched == 1
