# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Quick form of the robustness table (``bench/model_mismatch.py``; the full table in docs/evaluation.md).

Two base scenes of ``bench/accuracy.py`` rendered in our rooms with a physics the localizer does not
assume, localized with the wireless microphones:

- channel gains of +-6 dB leave the error as it is (PHAT whitens every channel);
- a speed of sound 1.5 % off (the largest error of the table) at least doubles the mean error, and giving
  the localizer the speed rendered (what the array file's ``speed_of_sound`` or ``air.temperature`` does)
  brings each scene back within 1 cm of its nominal error, and the speed search (``air.estimate_speed``,
  the localizer at 343 m/s) to within 1 cm of it or below;
- in scene 7 at c - 1.5 % with that speed given, the source's log-odds fall below the extraction's cut (0.76
  of a lobe 1.2 m above it): the search's vertical extent (``refinement.search_height``, on by default)
  finds it within 1 cm, and so do the peak candidates (``refinement.peak_candidates`` = 8); with neither the
  wrong estimate's margin is below a tenth of its score (the bench's ``UNCERTAIN_MARGIN``), where the
  nominal scenes 0 and 1 hold about a third;
- in scene 7 at 0 dB SNR the evidence breaks into 10 clusters and the source lies 0.47 m from the nearest:
  the search reach that grows with the clusters' spread (``refinement.search_spread``, on by default) finds
  it, the fixed 0.3 m reach does not;
- in scene 0 with a second source 6 dB weaker, the extraction keeps the first source only; explaining it
  away (``acoustics.explaining_away``, on by default) lists the second as a further source, and the
  one-source scenes 0 and 1 get none;
- in scene 10 the weaker second source holds more of the evidence and is listed first, the louder first
  source as a further one: ranked by their levels (``acoustics.source_level``: 5.1 dB apart, rendered 6)
  the louder is put first, with ``explaining_away.level_lead`` 0 it stays second;
- in scene 33 the louder first source, 3.4-4.6 m from the microphones, is listed 0.26 m above itself and
  scores less than the second: climbing the residual energy (``explaining_away.climb_reach``) takes it to
  within 5 cm, and it is put first by its level; without the climb it is not found; in scene 55 the two
  sources tie in energy (the first source in the second's ambiguity set): the first keeps its energy once
  the second is explained away, so it is a further source, and it is put first by its level;
- in scenes 3 and 10 with every microphone 1 cm off, claiming that 1 cm as the microphones' uncertainty
  lets the delay fit (``acoustics.delay_fit``, ``refinement.delay_fit``, on by default) take each estimate
  from about 2 cm off to under 1 cm; with the fit off the claim changes nothing.
"""

from dataclasses import replace
from pathlib import Path
import sys

import numpy as np
import pytest

from dynarray_ros.acoustics.explaining_away import ExplainingAwaySettings
from dynarray_ros.acoustics.source_refinement import RefinementSettings
from dynarray_ros.evaluation import scenes

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'bench'))

import model_mismatch  # noqa: E402

SEEDS = (0, 1)


def _errors(condition, seeds=SEEDS, refinement=None):
    out = []
    for seed in seeds:
        rec, scene = model_mismatch.record_mismatched(scenes.random_scene(seed), condition)
        settings = model_mismatch.localizer_settings(condition)
        if refinement is not None:
            settings['refinement'] = refinement
        out.append(scenes.localize_scene(scene, rec, use_wireless=True, **settings).error)
    return np.array(out)


def _localized(condition, seed, **settings):
    rec, scene = model_mismatch.record_mismatched(scenes.random_scene(seed), condition)
    res = scenes.localize_scene(scene, rec, use_wireless=True, keep_localizer=True, **settings)
    return res.clusters, res.localizer.last_explaining_away


def test_gains_speed_of_sound_and_its_remedy():
    nominal = _errors('nominal')
    assert np.all(nominal < 0.05), nominal
    np.testing.assert_allclose(_errors('gain6dB'), nominal, atol=0.005)
    assert np.mean(_errors('c+1.5%')) > 2.0 * np.mean(nominal)
    np.testing.assert_allclose(_errors('c+1.5%told'), nominal, atol=0.01)
    estimated = _errors('c+1.5%est')
    assert np.all(estimated <= nominal + 0.01), (estimated, nominal)


#: the refinement searching within its reach only (``search_height`` 0), as before its vertical extent
REACH_ONLY = RefinementSettings(search_height=0.0)


def test_a_source_below_the_extraction_cut_is_found_by_the_vertical_search_or_the_peak_candidates():
    nominal = _errors('nominal', (7,))
    np.testing.assert_allclose(_errors('c-1.5%told', (7,)), nominal, atol=0.01)     # measured 0.010 m
    assert _errors('c-1.5%told', (7,), refinement=REACH_ONLY)[0] > 1.0      # the source is not even scored
    with_peaks = _errors('c-1.5%told', (7,), refinement=replace(REACH_ONLY, peak_candidates=8))
    np.testing.assert_allclose(with_peaks, nominal, atol=0.01)


def test_a_gross_error_has_a_small_relative_margin():
    entries, _ = _localized('c-1.5%told', 7, refinement=REACH_ONLY)
    assert np.linalg.norm(entries[0].centroid - scenes.random_scene(7).source_position) > 1.0
    assert model_mismatch.relative_margin(entries) < model_mismatch.UNCERTAIN_MARGIN       # measured 0.094
    for seed in SEEDS:
        entries, _ = _localized('nominal', seed)
        assert model_mismatch.relative_margin(entries) > 2 * model_mismatch.UNCERTAIN_MARGIN  # 0.30, 0.38


def test_margin_flags_count_gross_and_good_estimates_below_the_uncertain_margin():
    errors = [0.01, 0.8, 1.2, 0.05, 0.3]
    margins = [0.3, 0.05, np.nan, 0.02, 0.01]        # NaN: an unrefined estimate, nothing vouches for it
    assert model_mismatch.margin_flags(errors, margins) == (2, 2, 1, 2)
    assert np.isnan(model_mismatch.relative_margin([]))                                  # no entry


def test_ratio_interval_is_a_paired_bootstrap():
    reference = np.random.default_rng(1).uniform(0.01, 1.0, 30)
    np.testing.assert_allclose(model_mismatch.ratio_interval(2 * reference, reference), (2.0, 2.0))
    heavy = reference.copy()
    heavy[3] += 5.0                     # one gross scene: the ratio is 1.32
    lo, hi = model_mismatch.ratio_interval(heavy, reference)
    # the resamples that miss that scene ((29/30)^30, 36 % of them) give exactly 1: the interval reaches 1
    assert lo == 1.0 and hi > heavy.mean() / reference.mean() + 0.3
    for bad in (reference[:-1], [], reference.reshape(5, 6)):
        with pytest.raises(ValueError, match='same scenes'):
            model_mismatch.ratio_interval(bad, reference if len(bad) else [])


def test_scattered_evidence_at_0_db_is_searched_as_far_as_its_clusters_spread():
    assert _errors('snr0dB', (7,))[0] < 0.05                 # measured 0.015 m
    fixed = _errors('snr0dB', (7,), refinement=RefinementSettings(search_spread=0.0))
    assert fixed[0] > 0.5                                      # measured 1.116 m


def test_a_weaker_second_source_is_found_by_explaining_the_first_away():
    scene = scenes.random_scene(0)
    first, second = scene.source_position, model_mismatch.second_source_position(scene)
    entries, report = _localized('second', 0)
    assert report.found == 1 and report.z[0] >= ExplainingAwaySettings().detection_z     # measured 11.8
    assert np.linalg.norm(entries[0].centroid - first) < 0.05
    assert np.linalg.norm(entries[1].centroid - second) < 0.05 and entries[1].margin >= 0.0
    off, _ = _localized('second', 0, explaining_away=ExplainingAwaySettings(further_sources=0))
    assert min(np.linalg.norm(e.centroid - second) for e in off) > 1.0       # not listed without it
    for seed in SEEDS:
        assert _localized('nominal', seed)[1].found == 0


def test_a_louder_source_listed_second_is_put_first_by_its_level():
    scene = scenes.random_scene(10)
    first, second = scene.source_position, model_mismatch.second_source_position(scene)
    entries, report = _localized('second', 10)
    assert report.found == 1 and np.linalg.norm(entries[0].centroid - first) < 0.05    # measured 0.011 m
    assert np.linalg.norm(entries[1].centroid - second) < 0.05
    louder = 10 * np.log10(entries[0].level / entries[1].level)
    assert 3.0 < louder < 9.0, louder                                    # rendered 6 dB; measured 5.1 dB
    unranked, _ = _localized('second', 10, explaining_away=ExplainingAwaySettings(level_lead=0.0))
    assert np.linalg.norm(unranked[0].centroid - second) < 0.05        # the weaker, by its evidence
    assert np.linalg.norm(unranked[1].centroid - first) < 0.05


def test_a_louder_source_held_off_its_lobe_or_tied_with_the_weaker_is_found_and_put_first():
    for seed in (33, 55):
        scene = scenes.random_scene(seed)
        first, second = scene.source_position, model_mismatch.second_source_position(scene)
        entries, report = _localized('second', seed)
        assert report.found >= 1 and report.ambiguity == 1
        assert np.linalg.norm(entries[0].centroid - first) < 0.06            # measured 0.042, 0.035 m
        assert np.linalg.norm(entries[1].centroid - second) < 0.05
        assert entries[0].level > 2.0 * entries[1].level                     # measured 3.5, 2.6 times
    scene = scenes.random_scene(33)
    first, second = scene.source_position, model_mismatch.second_source_position(scene)
    held, _ = _localized('second', 33, explaining_away=ExplainingAwaySettings(climb_reach=0.0))
    assert np.linalg.norm(held[0].centroid - second) < 0.05                  # the weaker first
    assert min(np.linalg.norm(e.centroid - first) for e in held) > 0.2       # measured 0.26 m


def test_microphones_off_by_a_claimed_centimetre_are_fitted_by_the_delay_fit():
    untold = _errors('mic1cm', seeds=(3, 10))
    claimed = _errors('mic1cm-sigma', seeds=(3, 10))
    unfitted = _errors('mic1cm-sigma', seeds=(3, 10), refinement=RefinementSettings(delay_fit=False))
    assert np.all(untold > 0.015), untold
    assert np.all(claimed < 0.01) and np.all(claimed < 0.5 * untold), (claimed, untold)
    np.testing.assert_array_equal(unfitted, untold)


def test_unknown_condition_is_refused():
    try:
        model_mismatch.record_mismatched(scenes.random_scene(0), 'c+3%')
    except ValueError as exc:
        assert 'c+3%' in str(exc)
    else:
        raise AssertionError('an unknown condition was accepted')
