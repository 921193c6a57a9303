# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Explaining away: a weaker second source is listed once the first is taken out; one source gives none."""

import numpy as np
import pytest

from dynarray_ros.acoustics.explaining_away import (explain_away, ExplainingAwaySettings, null_points,
                                                    NULL_SEED)
from dynarray_ros.acoustics.floor_reflection import FloorReflection, ResidualView, STACKED_POINTS
from dynarray_ros.acoustics.source_extraction import extract_sources
from dynarray_ros.acoustics.source_refinement import refine_sources, RefinementSettings
from dynarray_ros.core.spatial_grid import GridSpec

C = 343.0
GRID = GridSpec([0.0, 0.0, 0.0], [4.0, 4.0, 2.0], 0.1)
# four microphones at several heights, two geometries (a robot's two stops: every microphone moved)
STOPS = [np.array([[0.5, 0.6, 0.4], [3.4, 0.5, 1.7], [3.5, 3.3, 0.9], [0.6, 3.4, 1.4]]),
         np.array([[0.9, 0.4, 1.6], [3.2, 0.9, 0.5], [3.1, 3.6, 1.3], [0.4, 3.0, 0.7]])]
# at cell centres: the stand-in evidence below samples each cell at its centre
FIRST = np.array([1.35, 2.45, 1.45])
SECOND = np.array([2.95, 1.25, 0.75])


def _tables(store_mics, sources, rng, n_table=801, max_delay=0.012, width_s=4e-5, image_gain=0.5):
    """``(lookup, table)`` pairs: each source a Gaussian peak at its direct and floor-image delays."""
    out = []
    t = np.linspace(-max_delay, max_delay, n_table)
    for a in range(len(store_mics)):
        for b in range(a + 1, len(store_mics)):
            pa, pb = store_mics[a], store_mics[b]
            table = 0.02 * rng.standard_normal(n_table)
            for pos, gain in sources:
                image = pos * [1, 1, -1]
                for q, g in ((pos, gain), (image, image_gain * gain)):
                    tau = (np.linalg.norm(q - pb) - np.linalg.norm(q - pa)) / C
                    table += g * np.exp(-0.5 * ((t - tau) / width_s) ** 2)
            lookup = type('L', (), {'pos_a': pa, 'pos_b': pb, 'max_delay': max_delay, 'n_table': n_table})
            out.append((lookup, table.astype(np.float32)))
    return out


def _store(sources, packets=6, seed=3, stops=STOPS, image_gain=0.5, width_s=4e-5):
    rng = np.random.default_rng(seed)
    floor = FloorReflection(0.0, C)
    for mics in stops:
        for _ in range(packets):
            floor.add(_tables(mics, sources, rng, image_gain=image_gain, width_s=width_s))
    return floor


def _entries(floor, log_odds):
    clusters = extract_sources(GRID, log_odds, 0.9)
    return refine_sources(GRID, log_odds, clusters, floor, RefinementSettings())


def _log_odds(floor):
    """Stand-in evidence: the direct + image energy at every cell centre, positive part."""
    e = floor.energy(GRID.centers_of(np.arange(GRID.n_cells)))
    return np.maximum(e - np.median(e), 0.0)


def test_with_nothing_explained_the_residual_is_the_energy():
    floor = _store([(FIRST, 1.0)])
    pts = FIRST + np.random.default_rng(0).uniform(-0.5, 0.5, (50, 3))
    view = ResidualView(floor, np.zeros((0, 3)), 0.03, 0.06)
    for weight in (None, 0.0, 0.5):
        np.testing.assert_allclose(view.energy(pts, weight), floor._sum(floor._groups, pts, weight),
                                   rtol=1e-12)


def test_the_view_scores_every_geometry_in_one_pass_as_the_sum_of_each():
    floor = _store([(FIRST, 1.0), (SECOND, 0.6)])
    view = ResidualView(floor, FIRST[None], 0.03, 0.06).explaining(SECOND)
    # each geometry masked on its own, as the view's one stacked group is
    each = list(floor._groups)
    for src in (FIRST, SECOND):
        both = np.vstack([src, src * [1, 1, -1]])
        each = [g.masked(g._delays(both, C), 0.03 / C, 0.06 / C) for g in each]
    # more points than one pass takes, so the passes' results are joined in order
    pts = np.random.default_rng(1).uniform([0, 0, 0], [4, 4, 2], (2 * STACKED_POINTS + 17, 3))
    for weight in (None, 0.0, 0.5):
        per_geometry = floor._sum(each, pts, weight)
        np.testing.assert_allclose(view.energy(pts, weight), per_geometry, rtol=1e-12, atol=1e-12)
    assert view.energy(np.zeros((0, 3)), 0.5).shape == (0,)
    assert ResidualView(FloorReflection(), FIRST[None], 0.03, 0.06).energy(pts[:3], 0.5).tolist() == [0, 0, 0]


def test_at_an_explained_source_only_the_background_is_left():
    floor = _store([(FIRST, 1.0)])
    backgrounds = [g.background() for g in floor._groups]
    off = FIRST + [0.01, -0.01, 0.01]           # a located position a centimetre or two off
    direct = ResidualView(floor, off[None], 0.03, 0.06).energy(FIRST[None], None)[0]
    assert direct == pytest.approx(sum(float(b.sum()) for b in backgrounds), rel=1e-9)
    assert floor.energy(FIRST[None])[0] > 20 * abs(direct)          # the peaks were there
    # without the peak search the lobes around the off position miss part of the peaks
    assert ResidualView(floor, off[None], 0.01, 0.0).energy(FIRST[None], None)[0] > 5 * abs(direct)
    # the store itself is left as it was
    np.testing.assert_array_equal(floor.energy(FIRST[None]), _store([(FIRST, 1.0)]).energy(FIRST[None]))


def test_a_weaker_second_source_is_listed_after_the_first():
    floor = _store([(FIRST, 1.0), (SECOND, 0.4)])
    lo = _log_odds(floor)
    entries = _entries(floor, lo)
    assert np.linalg.norm(entries[0].centroid - FIRST) < 0.05
    assert all(np.linalg.norm(e.centroid - SECOND) > 0.3 for e in entries)     # not extracted
    out, report = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings())
    assert report.found == 1 and report.z[0] >= ExplainingAwaySettings().detection_z
    assert np.linalg.norm(out[1].centroid - SECOND) < 0.05
    assert out[1].margin >= 0.0 and out[1].score < entries[0].score
    assert len(out) == len(entries) + 1                  # a third was looked for, and is not there
    # the same call again gives the same entries (fixed random points)
    again, _ = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings())
    np.testing.assert_array_equal(again[1].centroid, out[1].centroid)


def test_one_source_gives_no_further_source_and_none_when_switched_off():
    floor = _store([(FIRST, 1.0)])
    lo = _log_odds(floor)
    entries = _entries(floor, lo)
    out, report = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings())
    assert report.found == 0 and [id(e) for e in out] == [id(e) for e in entries]
    floor2 = _store([(FIRST, 1.0), (SECOND, 0.4)])
    off, none = explain_away(GRID, _log_odds(floor2), floor2, _entries(floor2, _log_odds(floor2)),
                             ExplainingAwaySettings(further_sources=0))
    assert none is None and len(off) == len(_entries(floor2, _log_odds(floor2)))
    assert explain_away(GRID, lo, FloorReflection(), entries, ExplainingAwaySettings())[1] is None
    assert explain_away(GRID, lo, floor, [], ExplainingAwaySettings()) == ([], None)
    unrefined = extract_sources(GRID, lo, 0.9)                  # score NaN: nothing to compare with
    assert explain_away(GRID, lo, floor, unrefined, ExplainingAwaySettings())[1] is None


def _with_bump(log_odds, point, fraction):
    """``log_odds`` with the cell of ``point`` (3,) m raised to ``fraction`` of the peak (a local maximum)."""
    out = log_odds.copy()
    out[int(GRID.index_of(np.atleast_2d(point))[0])] = fraction * log_odds.max()
    return out


def test_a_candidate_climbs_to_the_residual_peak_a_few_cells_from_where_it_starts():
    # the second source's only candidate is a log-odds maximum 0.25 m above it (a far source's lobe); peaks
    # one sample wide at 11025 Hz, as GCC-PHAT's main lobe
    floor = _store([(FIRST, 1.0), (SECOND, 0.6)], width_s=9e-5)
    start = SECOND + [0.0, 0.0, 0.25]
    lo = _with_bump(_log_odds(_store([(FIRST, 1.0)])), start, 0.5)
    entries = _entries(floor, lo)
    assert all(np.linalg.norm(e.centroid - SECOND) > 0.2 for e in entries)
    out, report = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings())
    assert report.found == 1 and np.linalg.norm(out[1].centroid - SECOND) < 0.03
    # without the climb the placement reaches half a cell: 0.2 m or more from the source, if it is listed
    still, near = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings(climb_reach=0.0))
    assert near.found == 0 or np.linalg.norm(still[1].centroid - SECOND) > 0.15
    assert near.z[0] < report.z[0]
    # the climb stays within its reach of the start (then the fine lattice, an eighth of a cell each way)
    short, within = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings(climb_reach=0.1))
    fine = np.sqrt(3) * GRID.resolution / 8
    assert within.found == 1 and np.linalg.norm(short[1].centroid - start) <= 0.1 + fine + 1e-9
    assert np.linalg.norm(short[1].centroid - SECOND) > 0.1


def test_an_entry_tied_with_the_first_that_keeps_its_energy_is_a_source_of_its_own():
    floor = _store([(FIRST, 1.0), (SECOND, 0.97)])
    lo = _log_odds(floor)
    entries = _entries(floor, lo)
    tied = [e for e in entries if e.score >= RefinementSettings().alternative_fraction * entries[0].score]
    assert len(tied) == 2            # both sources in the first's ambiguity set
    out, report = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings())
    assert report.ambiguity == 1 and report.found == 1
    assert {tuple(np.round(out[0].centroid, 1)), tuple(np.round(out[1].centroid, 1))} == \
        {tuple(np.round(tied[0].centroid, 1)), tuple(np.round(tied[1].centroid, 1))}
    assert out[1].margin >= 0.0


def test_a_mirror_tied_with_the_first_stays_in_its_ambiguity_set():
    # every microphone at one height and no floor image: a point and its mirror across that plane have the
    # same delays, so explaining away the first takes the mirror's energy too
    flat = [m * [1.0, 1.0, 0.0] + [0.0, 0.0, 1.0] for m in STOPS]
    floor = _store([(FIRST, 1.0)], stops=flat, image_gain=0.0)
    lo = _log_odds(floor)
    entries = _entries(floor, lo)
    a, b = entries[0].centroid, entries[1].centroid         # each other's mirror across z = 1 m
    assert np.linalg.norm(a[:2] - b[:2]) < 0.03 and abs(a[2] + b[2] - 2.0) < 0.03 and abs(a[2] - b[2]) > 0.5
    assert entries[1].score >= RefinementSettings().alternative_fraction * entries[0].score
    out, report = explain_away(GRID, lo, floor, entries, ExplainingAwaySettings())
    assert report.found == 0 and report.ambiguity >= 2
    assert [id(e) for e in out] == [id(e) for e in entries]


def test_null_points_are_inside_the_grid_and_fixed():
    a, b = null_points(GRID, 300), null_points(GRID, 300)
    np.testing.assert_array_equal(a, b)
    assert np.all(a >= np.asarray(GRID.min) - 1e-9) and np.all(a <= np.asarray(GRID.max) + 1e-9)
    assert NULL_SEED == 20261218


@pytest.mark.parametrize('bad', [{'detection_z': -1.0}, {'further_sources': -1}, {'lobe': 2.0},
                                 {'candidate_fraction': 0.0}, {'null_points': 3},
                                 {'climb_reach': -0.1}, {'climb_reach': float('nan')}])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError):
        ExplainingAwaySettings(**bad)


def test_malformed_evidence_and_sources_are_refused_clearly():
    floor = _store([(FIRST, 1.0)])
    lo = _log_odds(floor)
    entries = _entries(floor, lo)
    with pytest.raises(ValueError, match='log_odds must be'):
        explain_away(GRID, lo[:-1], floor, entries, ExplainingAwaySettings())
    bad = lo.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match='log_odds must be'):
        explain_away(GRID, bad, floor, entries, ExplainingAwaySettings())
    for points in ([[1.0, 2.0]], [[1.0, np.inf, 0.5]]):
        with pytest.raises(ValueError, match='located sources'):
            ResidualView(floor, points, 0.03, 0.06)
