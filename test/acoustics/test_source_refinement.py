# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Sub-cell source refinement (``source_refinement.refine_sources``) on the paper's hardest geometry.

Two microphones moved to three places give three TDOA shells in 3D.  On the 0.1 m grid every shell is a
cell or two thick, so shells crossing at a grazing angle leave a long cluster at full evidence whose
weighted centroid is far from where the delays meet, and the shells meet in more than one point.  The
refinement reads the exact GCC-PHAT energy at sub-cell points (direct path + floor image) and must find
the source where the centroid does not.
"""

from dataclasses import replace
from pathlib import Path
import re
from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics.floor_reflection import FloorReflection
from dynarray_ros.acoustics.source_extraction import extract_sources
from dynarray_ros.acoustics.source_refinement import (cluster_spread, refine_sources, RefinementSettings,
                                                      search_reach)
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import settings_from_mapping, TunableError
from dynarray_ros.evaluation import hand_trials
from dynarray_ros.evaluation.sound_levels import Levels

CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'array.yaml'


@pytest.fixture(scope='module')
def three_position_grids():
    """Experiment-A trial 0 reduced to four pair positions: its four 3-position grids, known positions."""
    config = load_array_config(str(CONFIG))
    trial = hand_trials.make_hand_trial(0, config)
    keep = [1, 3, 4, 7]
    trial = replace(trial, positions=[trial.positions[i] for i in keep],
                    markers=[trial.markers[i] for i in keep])
    return hand_trials.run_hand_trial(trial, config, variants=('known',), sizes=(3,),
                                      levels=Levels(ego_dba=None))


def test_refined_estimates_find_the_source_where_the_weighted_centroid_misses(three_position_grids):
    combos = three_position_grids.combinations
    assert len(combos) == 4
    refined = np.array([c.error_3d for c in combos])
    centroid = np.array([c.error_3d_centroid for c in combos])
    # measured: 0.007-0.010 m refined; the paper's centroid of the largest-L_c cluster 0.03-1.05 m
    assert np.all(refined < 0.05)
    assert np.sum(centroid > 0.2) >= 3
    assert np.all(np.array([c.margin for c in combos]) > 0)


def _pair_store(pos_a, pos_b, peaks, c=343.0, n_table=801, width=1e-4):
    """
    A store of one pair whose table has a Gaussian peak (std ``width`` s, about a GCC-PHAT main lobe)
    at the direct delay of each ``(point (3,), height)`` of ``peaks`` and one of ``height * image`` at
    its floor image's delay (``peaks``: list of (point, height, image)).
    """
    floor = FloorReflection(0.0, c)
    lk = SimpleNamespace(pos_a=pos_a, pos_b=pos_b, max_delay=np.linalg.norm(pos_b - pos_a) / c,
                         n_table=n_table)
    delays = np.linspace(-lk.max_delay, lk.max_delay, n_table)
    table = np.zeros(n_table)
    for point, height, image in peaks:
        for q, h in ((point, height), (point * [1, 1, -1], height * image)):
            tau = (np.linalg.norm(q - pos_b) - np.linalg.norm(q - pos_a)) / c
            table += h * np.exp(-0.5 * ((delays - tau) / width) ** 2)
    floor.add([(lk, table)])
    return floor


def test_floor_image_breaks_the_tie_between_two_exact_intersections():
    """Two clusters whose direct delays fit every pair: the one whose floor image is heard wins."""
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
    source = np.array([0.52, -0.33, 1.23])
    ghost = np.array([-0.7, 0.9, 0.45])
    rng = np.random.default_rng(3)
    store = FloorReflection(0.0, 343.0)
    for _ in range(3):
        a, b = rng.uniform([-1.8, -1.8, 0.3], [1.8, 1.8, 1.8], (2, 3))
        # the pair hears the source with its floor reflection; the ghost fits its direct delay too
        store.extend(_pair_store(a, b, [(source, 1.0, 0.4), (ghost, 1.0, 0.0)]))
    lo = np.zeros(grid.n_cells)
    for p, extra in ((source, 0), (ghost, 2)):
        i = grid.index_of(p[None])[0]
        lo[i:i + 2 + extra] = 10.0          # the ghost's cluster is the larger: it leads by L_c
    clusters = extract_sources(grid, lo, 0.9)
    assert np.linalg.norm(clusters[0].centroid - ghost) < 0.2
    out = refine_sources(grid, lo, clusters, store)
    # measured 0.054 m (subdivisions 4; 0.026 m with 3): 5 cm from the source the first pair's image
    # TDOA clears image_separation (6.3 against 4.7 cm of path) and reads its image peak, E 3.79
    # against 3.56 at the source; the ghost is 1.4 m away
    assert np.linalg.norm(out[0].centroid - source) < 0.06
    assert out[0].margin > 0 and out[1].margin < 0
    assert out[0].weighted_centroid is not None
    # direct path only: the two intersections fit equally well, the margin is about zero
    flat = refine_sources(grid, lo, clusters, store, RefinementSettings(image_weight=0.0))
    assert abs(flat[0].margin) < 0.1 * flat[0].score


def test_refinement_without_stored_tables_returns_the_clusters_unchanged():
    grid = GridSpec([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0], 0.1)
    lo = np.zeros(grid.n_cells)
    lo[grid.index_of(np.array([[0.2, 0.1, 0.5]]))[0]] = 5.0
    clusters = extract_sources(grid, lo)
    assert refine_sources(grid, lo, clusters, FloorReflection()) == clusters


def _source_store(source, rng, n_pairs=4):
    """Pairs at random positions hearing ``source`` (3,) m with its floor reflection."""
    store = FloorReflection(0.0, 343.0)
    for _ in range(n_pairs):
        a, b = rng.uniform([-1.8, -1.8, 0.3], [1.8, 1.8, 1.8], (2, 3))
        store.extend(_pair_store(a, b, [(source, 1.0, 0.4)]))
    return store


def test_the_search_reaches_the_source_cell_just_below_the_cut():
    """The source's cell at 0.8 of the peak, a cell 0.2 m away at the peak: the refinement finds it."""
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
    source = np.array([0.52, -0.33, 1.23])
    store = _source_store(source, np.random.default_rng(5))
    lo = np.zeros(grid.n_cells)
    lo[grid.index_of((source + [0.2, 0.0, 0.0])[None])[0]] = 10.0
    lo[grid.index_of(source[None])[0]] = 8.0
    clusters = extract_sources(grid, lo, 0.9)
    assert len(clusters) == 1 and np.linalg.norm(clusters[0].centroid - source) > 0.15
    out = refine_sources(grid, lo, clusters, store)
    assert np.linalg.norm(out[0].centroid - source) < 0.05
    # confined to the cluster's own cell, the estimate stays there
    own = refine_sources(grid, lo, clusters, store, RefinementSettings(search_fraction=1.0))
    assert np.linalg.norm(own[0].centroid - source) > 0.1
    # beyond the reach, or below the fraction, the cell is not searched
    far = refine_sources(grid, lo, clusters, store, RefinementSettings(search_reach=0.1))
    assert np.linalg.norm(far[0].centroid - source) > 0.1
    low = refine_sources(grid, lo, clusters, store, RefinementSettings(search_fraction=0.85))
    assert np.linalg.norm(low[0].centroid - source) > 0.1


def _lobes(offset):
    """Log-odds (grid, lo), source (3,) m: the peak cell at ``offset`` (3,) m from the source (0.8 of it)."""
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
    source = np.array([0.52, -0.33, 0.53])
    lo = np.zeros(grid.n_cells)
    lo[grid.index_of((source + offset)[None])[0]] = 10.0
    lo[grid.index_of(source[None])[0]] = 8.0
    return grid, lo, source


def test_the_search_reaches_a_second_lobe_above_or_below_where_the_microphones_span_heights():
    """A far source's height is fixed least: its own lobe 1.1 m below the peak, the floor image decides."""
    grid, lo, source = _lobes([0.0, 0.0, 1.1])
    clusters = extract_sources(grid, lo, 0.9)
    assert len(clusters) == 1 and np.linalg.norm(clusters[0].centroid - source) > 1.0
    store = _source_store(source, np.random.default_rng(5))
    assert FloorReflection().microphone_height_span() == 0.0                 # nothing stored
    assert store.microphone_height_span() > RefinementSettings().min_height_span
    out = refine_sources(grid, lo, clusters, store)
    assert np.linalg.norm(out[0].centroid - source) < 0.05
    # without the taller search the estimate stays at the peak's lobe
    flat = refine_sources(grid, lo, clusters, store, RefinementSettings(search_height=0.0))
    assert np.linalg.norm(flat[0].centroid - source) > 1.0
    # microphones at one height: the search stays within the reach (a mirror lobe is extracted with its twin)
    level = FloorReflection(0.0, 343.0)
    rng = np.random.default_rng(5)
    for _ in range(4):
        a, b = rng.uniform([-1.8, -1.8, 1.2], [1.8, 1.8, 1.2], (2, 3))
        level.extend(_pair_store(a, b, [(source, 1.0, 0.4)]))
    assert level.microphone_height_span() == 0.0
    assert np.linalg.norm(refine_sources(grid, lo, clusters, level)[0].centroid - source) > 1.0
    # the taller search is vertical only: the same lobe 1.1 m to the side is not searched
    grid, lo, source = _lobes([1.1, 0.0, 0.0])
    side = refine_sources(grid, lo, extract_sources(grid, lo, 0.9), store)
    assert np.linalg.norm(side[0].centroid - source) > 1.0


@pytest.mark.parametrize('values, message', [
    ({'search_height': -0.5}, 'search_height: -0.5 is outside 0 .. 100 m'),
    ({'search_height': float('nan')}, 'search_height: must be finite'),
    ({'min_height_span': 'tall'}, "min_height_span: must be a number, got 'tall'"),
    ({'min_height_span': 1e9}, 'min_height_span: 1e+09 is outside 0 .. 100 m'),
])
def test_bad_search_heights_are_refused_by_name(values, message):
    with pytest.raises(TunableError, match=re.escape(message)):
        RefinementSettings(**values)
    with pytest.raises(TunableError, match=re.escape('refinement.' + message)):     # as an array file sets it
        settings_from_mapping(RefinementSettings, values, 'refinement')


def test_cluster_spread_is_the_weighted_rms_distance_from_the_weighted_mean():
    one = SimpleNamespace(centroid=np.array([1.0, 2.0, 0.5]), log_likelihood=30.0)
    assert cluster_spread([one]) == 0.0 and cluster_spread([]) == 0.0
    two = [SimpleNamespace(centroid=np.array([0.0, 0.0, 1.0]), log_likelihood=10.0),
           SimpleNamespace(centroid=np.array([2.0, 0.0, 1.0]), log_likelihood=10.0)]
    assert cluster_spread(two) == pytest.approx(1.0)
    # weights 3:1 put the mean at x = 0.5: rms sqrt((3 * 0.25 + 2.25) / 4)
    two[0].log_likelihood = 30.0
    assert cluster_spread(two) == pytest.approx(np.sqrt(0.75))
    settings = RefinementSettings(search_reach=0.3, search_spread=0.5)
    assert search_reach([one], settings) == 0.3
    assert search_reach(two, settings) == pytest.approx(0.5 * np.sqrt(0.75))
    assert search_reach(two, replace(settings, search_spread=0.0)) == 0.3


def _scattered(source, with_others):
    """Log-odds (grid, lo): the source's cell at 0.8 of the peak, 0.4 m from the highest cluster's cell."""
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
    lo = np.zeros(grid.n_cells)
    lo[grid.index_of((source + [0.4, 0.0, 0.0])[None])[0]] = 10.0
    if with_others:                     # packets that disagree: clusters scattered over metres
        lo[grid.index_of((source + [-1.5, 0.9, 0.0])[None])[0]] = 9.8
        lo[grid.index_of((source + [0.2, 1.4, -0.6])[None])[0]] = 9.6
    lo[grid.index_of(source[None])[0]] = 8.0
    return grid, lo


def test_the_search_reaches_farther_where_the_clusters_are_scattered():
    """A far source or a mismatched model: the evidence breaks up, the source's cell lies beyond 0.3 m."""
    source = np.array([0.52, -0.33, 1.23])
    store = _source_store(source, np.random.default_rng(5))
    grid, lo = _scattered(source, with_others=True)
    clusters = extract_sources(grid, lo, 0.9)
    assert len(clusters) == 3 and 0.5 * cluster_spread(clusters) > 0.45
    out = refine_sources(grid, lo, clusters, store)
    assert np.linalg.norm(out[0].centroid - source) < 0.05
    # with the reach fixed at 0.3 m the source's cell is not scored
    fixed = refine_sources(grid, lo, clusters, store, RefinementSettings(search_spread=0.0))
    assert min(np.linalg.norm(c.centroid - source) for c in fixed) > 0.3
    # one compact cluster (packets that agree): the reach stays 0.3 m, the cell 0.4 m away is not scored
    grid, lo = _scattered(source, with_others=False)
    compact = extract_sources(grid, lo, 0.9)
    assert len(compact) == 1
    out = refine_sources(grid, lo, compact, store)
    assert np.linalg.norm(out[0].centroid - source) > 0.3


def test_cells_of_clusters_beyond_max_clusters_are_searched_by_the_nearest_refined_one():
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
    source = np.array([-0.61, 0.44, 0.87])
    store = _source_store(source, np.random.default_rng(8))
    lo = np.zeros(grid.n_cells)
    first = grid.index_of((source + [0.0, 0.25, 0.0])[None])[0]
    lo[first:first + 3] = 10.0                         # the larger cluster, 0.25 m from the source
    lo[grid.index_of(source[None])[0]] = 9.5           # the source's own cluster, ranked second by L_c
    clusters = extract_sources(grid, lo, 0.9)
    assert len(clusters) == 2 and np.linalg.norm(clusters[1].centroid - source) < 0.1
    out = refine_sources(grid, lo, clusters, store, RefinementSettings(max_clusters=1))
    assert np.linalg.norm(out[0].centroid - source) < 0.05
    assert np.isnan(out[1].score)                      # the second stays listed, unrefined


def test_two_equal_hypotheses_inside_one_cluster_are_both_listed():
    """A cluster holding a source and a ghost that fit every delay alike: two entries, small margins."""
    grid = GridSpec([-2.0, -2.0, 0.0], [2.0, 2.0, 2.0], 0.1)
    source = np.array([0.52, -0.33, 1.23])
    ghost = source + [0.0, 0.0, -0.4]
    rng = np.random.default_rng(11)
    store = FloorReflection(0.0, 343.0)
    for _ in range(3):
        a, b = rng.uniform([-1.8, -1.8, 0.3], [1.8, 1.8, 1.8], (2, 3))
        store.extend(_pair_store(a, b, [(source, 1.0, 0.0), (ghost, 1.0, 0.0)]))
    lo = np.zeros(grid.n_cells)
    for z in np.arange(ghost[2], source[2] + 0.05, 0.1):
        lo[grid.index_of(np.array([[source[0], source[1], z]]))[0]] = 10.0
    clusters = extract_sources(grid, lo, 0.9)
    assert len(clusters) == 1
    out = refine_sources(grid, lo, clusters, store)
    assert len(out) == 2
    for p in (source, ghost):                           # an entry at each point (3 pairs: a few cm)
        assert min(np.linalg.norm(c.centroid - p) for c in out) < 0.08
    assert np.array_equal(out[0].cell_indices, out[1].cell_indices)
    assert abs(out[0].margin) < 0.1 * out[0].score and out[1].margin <= 0
    one = refine_sources(grid, lo, clusters, store, RefinementSettings(alternative_fraction=1.01))
    assert len(one) == 1 and one[0].margin == pytest.approx(out[0].margin)
