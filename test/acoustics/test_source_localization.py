# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The whole audio path: free-field localisation from several robot poses, source levels, skips, counters."""

from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics.floor_reflection import EnergyCache
from dynarray_ros.acoustics.source_localization import SourceLocalizer
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec

FS = 11025.0
C = 343.0
N = 2048
GRID = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.1)
NAMES = ['robot_left', 'robot_right', 'wireless_a', 'wireless_b']


def free_field(source, mics, rng, n=N, snr_db=10.0):
    """Broadband source at ``source`` heard at ``mics`` (k, 3): exact delays, 1/r, white sensor noise."""
    long = 4 * n
    spec = np.fft.rfft(rng.normal(size=long))
    f = np.fft.rfftfreq(long, 1.0 / FS)
    out = []
    for m in mics:
        r = np.linalg.norm(source - m)
        out.append(np.fft.irfft(spec * np.exp(-2j * np.pi * f * r / C), long)[long // 2:long // 2 + n] / r)
    out = np.array(out)
    noise = out.std(axis=1, keepdims=True) * 10 ** (-snr_db / 20)
    return out + noise * rng.normal(size=out.shape)


def _known(mics, sigma=0.005):
    return {n: KnownMicrophone(n, i, mics[i], sigma) for i, n in enumerate(NAMES) if mics[i] is not None}


@pytest.mark.parametrize('seed', [0, 1])
def test_robot_pair_plus_two_wireless_from_four_poses(seed):
    rng = np.random.default_rng(seed)
    source = rng.uniform([-2.0, -2.0, 0.5], [2.0, 2.0, 2.0])
    wireless = rng.uniform([-2.5, -2.5, 0.2], [2.5, 2.5, 1.5], (2, 3))
    loc = SourceLocalizer(GRID, FS, C)
    stamp = 0.0
    for _ in range(4):
        base = np.r_[rng.uniform(-2.0, 2.0, 2), 1.2]
        mics = np.array([base + [0, 0.15, 0], base - [0, 0.15, 0], wireless[0], wireless[1]])
        for _ in range(5):
            result = loc.process_packet(free_field(source, mics, rng), NAMES, stamp, _known(mics))
            stamp += N / FS
            assert result.used and result.reason == ''
    assert np.linalg.norm(result.best.centroid - source) < 0.1
    counters = loc.counters
    assert counters['packets_in'] == counters['packets_used'] == 20
    # 6 pairs at the first pose, then the 5 pairs involving a robot microphone at each new pose
    assert counters['lookup_rebuilds'] == 6 + 3 * 5
    # the source's level: unit RMS at 1 m in free field (acoustics.source_level), one geometry per pose
    assert loc.levels.n_geometries == 4
    assert result.best.level == pytest.approx(1.0, rel=0.15), result.best.level
    # evidence and store given from outside (a team's): their levels are not known here
    shared = loc.sources(loc.evidence.log_odds.copy(), loc.floor, EnergyCache(loc.refinement.cache_weight))
    assert np.linalg.norm(shared[0].centroid - source) < 0.1 and np.isnan(shared[0].level)
    loc.reset()
    assert loc.levels.n_geometries == 0 and loc.floor.n_geometries == 0


def test_skips_and_exclusions_are_counted_with_reasons():
    rng = np.random.default_rng(5)
    mics = np.array([[0.0, 0.15, 1.2], [0.0, -0.15, 1.2], [1.5, 1.0, 0.8], [-1.0, 2.0, 0.5]])
    frames = free_field(np.array([1.0, -1.0, 1.0]), mics, rng)
    loc = SourceLocalizer(GRID, FS, C)
    known = _known(mics)
    # 0 and 1 known microphones: skipped, never guessed
    r = loc.process_packet(frames, NAMES, 0.0, {})
    assert not r.used and 'too few' in r.reason
    r = loc.process_packet(frames, NAMES, 0.1, {'wireless_a': known['wireless_a']})
    assert not r.used and r.mic_ids == ['wireless_a']
    assert loc.evidence.n_updates == 0
    # a NaN channel is left out, the other three still make a measurement
    bad = frames.copy()
    bad[1, 100] = np.nan
    r = loc.process_packet(bad, NAMES, 0.2, known)
    assert r.used and r.mic_ids == ['robot_left', 'wireless_a', 'wireless_b'] and 'robot_right' in r.reason
    assert r.stats['n_pairs'] == 3
    # NaN in all but one channel: skipped
    bad[2:, 0] = np.inf
    r = loc.process_packet(bad, NAMES, 0.3, known)
    assert not r.used and 'too few' in r.reason
    # two microphones at the same place: the only pair is degenerate
    same = {'wireless_a': known['wireless_a'],
            'wireless_b': KnownMicrophone('wireless_b', 3, mics[2].copy(), 0.01)}
    r = loc.process_packet(frames, NAMES, 0.4, same)
    assert not r.used and 'degenerate' in r.reason
    # malformed packets
    assert 'bad_input' in loc.process_packet(frames[:3], NAMES, 0.5, known).reason
    assert 'bad_input' in loc.process_packet(frames, NAMES, float('nan'), known).reason
    c = loc.counters
    assert c['packets_in'] == 7 and c['packets_used'] == 1
    assert c['skipped_too_few_mics'] == 3 and c['skipped_no_valid_pair'] == 1 and c['bad_input'] == 2
    assert c['bad_channels'] == 1 + 3 and c['dropped_pairs'] == 1
    loc.reset()
    assert loc.evidence.n_updates == 0 and np.all(loc.evidence.log_odds == 0)


def test_from_config_object():
    cfg = SimpleNamespace(sample_rate=FS, speed_of_sound=340.0, grid=GRID)
    loc = SourceLocalizer.from_config(cfg, tuning={'evidence': {'forgetting': 0.05}})
    assert loc.likelihood.speed_of_sound == 340.0 and loc.evidence.forgetting == 0.05
    assert loc.grid == GRID and loc.sample_rate == FS
    with pytest.raises(ValueError, match=r'^extraction\.cluster_fractio: unknown setting'):
        SourceLocalizer.from_config(cfg, tuning={'extraction': {'cluster_fractio': 0.5}})
    with pytest.raises(ValueError, match='unknown settings sections'):
        SourceLocalizer.from_config(cfg, tuning={'extractions': {}})


def test_from_config_reads_the_array_file_tuning():
    from dynarray_ros.core.array_config import parse_array_config
    doc = {'sample_rate': FS, 'packet_samples': 2048, 'speed_of_sound': 343.0,
           'frames': {'world': 'odom', 'base': 'base_link'},
           'camera': {'frame': 'cam', 'position': [0, 0, 1], 'orientation': [0, 0, 0, 1]},
           'fiducials': {'dictionary': 'DICT_4X4_50', 'size': 0.1},
           'microphones': [{'name': 'a', 'channel': 0, 'mount': 'robot', 'position': [0, 0, 1]},
                           {'name': 'b', 'channel': 1, 'mount': 'robot', 'position': [0.3, 0, 1]}],
           'grid': {'min': [0, 0, 0], 'max': [2, 2, 1], 'resolution': 0.1},
           'tuning': {'likelihood': {'band_low_hz': 200, 'band_high_hz': 4000},
                      'refinement': {'image_weight': 0.0}, 'evidence': {'forgetting': 0.1}}}
    cfg = parse_array_config(doc)
    loc = SourceLocalizer.from_config(cfg, tuning={'evidence': {'p_max': 0.9}})
    assert loc.likelihood.band == (200.0, 4000.0)
    assert loc.refinement.image_weight == 0.0 and loc.refinement.cache_weight is None
    assert loc.evidence.forgetting == 0.1 and loc.evidence.p_max == 0.9


@pytest.mark.slow
def test_sources_after_every_packet_match_a_fresh_refinement():
    """The node's case: ``sources()`` after each packet (cached energies) equals a from-scratch refinement."""
    from dynarray_ros.acoustics.floor_reflection import EnergyCache
    from dynarray_ros.acoustics.source_extraction import ExtractionSettings
    from dynarray_ros.acoustics.source_refinement import RefinementSettings
    from dynarray_ros.evaluation import scenes
    scene = scenes.random_scene(4)
    rec = scenes.record_scene(scene)
    # fewer geometries kept than the scene's 4 locations: geometries are dropped too
    loc = SourceLocalizer(scene.grid, scene.sample_rate, speed_of_sound=scene.speed_of_sound,
                          extraction=ExtractionSettings(every_packet=False),
                          refinement=RefinementSettings(max_geometries=3, peak_candidates=8))
    checked = 0
    for k, stamps, packets in rec:
        known = scene.known_microphones(k, True)
        for stamp, frames in zip(stamps, packets):
            loc.process_packet(frames, scene.channel_names, stamp, known)
            cached = loc.sources()
            fresh = loc.sources(loc.evidence.log_odds, loc.floor, EnergyCache(loc.refinement.cache_weight))
            assert len(cached) == len(fresh)
            for a, b in zip(cached, fresh):
                np.testing.assert_allclose(a.centroid, b.centroid, atol=1e-9)
                assert a.score == pytest.approx(b.score, rel=1e-9)
                assert a.margin == pytest.approx(b.margin, rel=1e-9, abs=1e-9)
            checked += bool(cached)
    assert checked >= 30
    assert loc._energy_cache.hits > loc._energy_cache.misses
