# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Microphone tracks: outliers rejected, real moves accepted, still microphones fused, silent ones lost."""

import numpy as np
import pytest

from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.vision.mic_tracking import MicrophoneTracker, TrackerSettings

SIGMA = 0.01  # m, per-sighting 1-sigma
COV = np.eye(3) * SIGMA ** 2
HOME = np.array([1.0, 2.0, 0.8])


def sightings(rng, centre, n, sigma=SIGMA):
    return [centre + rng.normal(0.0, sigma, 3) for _ in range(n)]


def test_fusion_shrinks_the_uncertainty_and_the_error_but_never_below_the_floor():
    rng = np.random.default_rng(0)
    errs_single, errs_fused = [], []
    for trial in range(40):
        tr = MicrophoneTracker(TrackerSettings(process_noise=0.0, min_sigma=0.001), channels={'a': 2})
        zs = sightings(rng, HOME, 25)
        for k, z in enumerate(zs):
            tr.observe('a', 0.1 * k, z, COV)
        errs_single.append(np.linalg.norm(zs[0] - HOME))
        errs_fused.append(np.linalg.norm(tr.track('a').position - HOME))
    # 25 independent sightings: sigma / 5
    assert tr.track('a').sigma == pytest.approx(SIGMA / 5.0, rel=0.02)
    assert np.sqrt(np.mean(np.square(errs_fused))) < 0.3 * np.sqrt(np.mean(np.square(errs_single)))
    k = tr.known(2.4)['a']
    assert isinstance(k, KnownMicrophone) and k.channel == 2 and k.sigma == pytest.approx(SIGMA / 5, rel=0.02)
    # the floor: thousands of sightings cannot make the track more certain than min_sigma
    tr2 = MicrophoneTracker(TrackerSettings(process_noise=0.0, min_sigma=0.002))
    for k in range(2000):
        tr2.observe('a', 0.01 * k, HOME, COV)
    assert tr2.track('a').sigma == pytest.approx(0.002, rel=1e-6)
    assert tr2.counters['fused'] == 1999


def test_process_noise_keeps_a_long_fused_track_honest():
    tr = MicrophoneTracker(TrackerSettings(process_noise=0.002, min_sigma=0.0, mic_timeout_s=100.0))
    for k in range(400):
        tr.observe('a', 0.1 * k, HOME, COV)
    # steady state of the Riccati recursion P = (P + Q) R / (P + Q + R) for a random walk of 2 mm/sqrt(s)
    # seen at 10 Hz with 1 cm sightings: P ~ sqrt(Q R), 2.5 mm, where without it 400 sightings give 0.5 mm
    q, r = 0.002 ** 2 * 0.1, SIGMA ** 2
    p_ss = (-q + np.sqrt(q * q + 4 * q * r)) / 2
    sigma = tr.track('a').sigma
    assert sigma == pytest.approx(np.sqrt(p_ss), rel=0.02)
    assert sigma > 4 * SIGMA / np.sqrt(400)
    # uncertainty grows while unseen
    assert tr.known(40.0 + 25.0)['a'].sigma > 2.0 * sigma


def test_single_jump_is_rejected_as_an_outlier():
    rng = np.random.default_rng(1)
    tr = MicrophoneTracker(TrackerSettings(move_confirm=3))
    for k, z in enumerate(sightings(rng, HOME, 5)):
        assert tr.observe('a', 0.1 * k, z, COV) in ('new', 'fused')
    before = tr.track('a').position.copy()
    assert tr.observe('a', 0.6, HOME + [0.5, 0.0, 0.0], COV) == 'outlier'
    np.testing.assert_array_equal(tr.track('a').position, before)
    assert tr.observe('a', 0.7, HOME + rng.normal(0, SIGMA, 3), COV) == 'fused'
    # two more isolated glitches in different places never confirm a move
    assert tr.observe('a', 0.8, HOME + [0.0, 0.6, 0.0], COV) == 'outlier'
    assert tr.observe('a', 0.9, HOME + [0.0, -0.6, 0.3], COV) == 'outlier'
    assert tr.observe('a', 1.0, HOME + [-0.4, 0.0, 0.0], COV) == 'outlier'
    assert np.linalg.norm(tr.track('a').position - HOME) < 0.01
    assert tr.counters['outliers'] == 4 and tr.counters['moves'] == 0


def test_real_move_is_accepted_after_confirmation():
    rng = np.random.default_rng(2)
    tr = MicrophoneTracker(TrackerSettings(move_confirm=3))
    for k, z in enumerate(sightings(rng, HOME, 10)):
        tr.observe('a', 0.1 * k, z, COV)
    tr.pop_events()
    new_place = HOME + np.array([0.8, -0.3, 0.0])
    results = [tr.observe('a', 1.0 + 0.1 * k, z, COV) for k, z in enumerate(sightings(rng, new_place, 4))]
    assert results == ['outlier', 'outlier', 'moved', 'fused']
    assert np.linalg.norm(tr.track('a').position - new_place) < 0.015
    assert tr.counters['moves'] == 1
    assert [e.kind for e in tr.pop_events()] == ['moved']
    # the new place was fused from the confirming sightings: sigma ~ SIGMA / 2 after 4
    assert tr.track('a').sigma < 0.6 * SIGMA


def test_timeout_loses_the_microphone_once_and_a_new_sighting_restarts_it():
    tr = MicrophoneTracker(TrackerSettings(mic_timeout_s=2.0))
    tr.observe('a', 10.0, HOME, COV)
    tr.observe('b', 10.0, HOME + 1.0, COV)
    tr.observe('b', 11.5, HOME + 1.0, COV)
    assert set(tr.known(11.9)) == {'a', 'b'}
    assert set(tr.known(12.1)) == {'b'}
    events = tr.pop_events()
    assert [(e.kind, e.name) for e in events] == [('new', 'a'), ('new', 'b'), ('lost', 'a')]
    assert tr.known(12.2).keys() == {'b'} and tr.pop_events() == []  # lost is reported once
    assert tr.observe('a', 13.0, HOME + 0.3, COV) == 'new'  # anywhere: no memory of the old place
    assert tr.counters['losses'] == 1


def test_replay_restart_resets_instead_of_freezing():
    tr = MicrophoneTracker(TrackerSettings(mic_timeout_s=2.0))
    tr.observe('a', 1000.0, HOME, COV)
    assert tr.observe('a', 5.0, HOME + 0.5, COV) == 'new'  # clock went back 995 s: a new recording
    assert tr.counters['time_resets'] == 1
    np.testing.assert_allclose(tr.track('a').position, HOME + 0.5)


def test_bad_observations_are_refused_with_the_microphone_name():
    tr = MicrophoneTracker()
    with pytest.raises(ValueError, match="'a'.*position"):
        tr.observe('a', 0.0, [np.nan, 0, 0], COV)
    with pytest.raises(ValueError, match="'a'.*covariance"):
        tr.observe('a', 0.0, HOME, np.eye(2))
    with pytest.raises(ValueError, match='positive semi-definite'):
        tr.observe('a', 0.0, HOME, -COV)
    with pytest.raises(ValueError, match='move_confirm'):
        TrackerSettings(move_confirm=0)
    assert tr.tracks == {}
