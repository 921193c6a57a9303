# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""SpeedSearch: the refinement at the speed of sound that scores best, among factors of the configured one."""

from types import SimpleNamespace

import numpy as np
import pytest

from dynarray_ros.acoustics.air import AirSettings
from dynarray_ros.acoustics.floor_reflection import EnergyCache, FloorReflection
from dynarray_ros.acoustics.speed_search import parabola_vertex, SpeedSearch


def test_the_vertex_of_a_parabola_and_none_without_a_maximum():
    x = np.array([0.99, 1.0, 1.01])
    assert parabola_vertex(x, -(x - 1.004) ** 2) == pytest.approx(1.004)
    assert parabola_vertex(x, (x - 1.004) ** 2) is None      # a minimum
    assert parabola_vertex(x, 2 * x) is None                  # a line


def _refine_scoring(peak_speed, calls):
    """A refinement whose score is a parabola in the view's speed of sound, peaking at ``peak_speed``."""
    def refine(view, cache):
        calls.append((view.speed_of_sound, view, cache))
        return [SimpleNamespace(score=10.0 - (view.speed_of_sound - peak_speed) ** 2, c=view.speed_of_sound)]
    return refine


def test_the_best_speed_is_found_between_the_steps_and_the_views_are_kept():
    floor, cache = FloorReflection(speed_of_sound=343.0), EnergyCache(0.5)
    search = SpeedSearch(343.0, 0.03, 0.0075, 0.5)
    assert len(search.factors) == 9 and search.factors[4] == 1.0
    calls = []
    out = search.best(_refine_scoring(348.4, calls), floor, cache)
    assert len(calls) == 10                                    # 9 steps and the vertex
    assert out[0].c == pytest.approx(348.4) and search.speed_of_sound == pytest.approx(348.4)
    at_343 = [c for c in calls if c[0] == 343.0]
    assert at_343[0][1] is floor and at_343[0][2] is cache     # the configured speed reads the store itself
    views = {round(c[0], 6): (c[1], c[2]) for c in calls}
    again = []
    search.best(_refine_scoring(348.4, again), floor, cache)
    for speed, view, c in again:                                # the same views and caches next time
        assert views[round(speed, 6)] == (view, c)
    # a view shares the stored tables: it sees what is added to the store after it was made
    assert all(v.n_geometries == floor.n_geometries == 0 for v, _ in views.values())


def test_the_search_keeps_the_configured_speed_when_it_scores_best_and_is_bounded_by_the_range():
    floor, cache = FloorReflection(speed_of_sound=343.0), EnergyCache(0.5)
    search = SpeedSearch(343.0, 0.03, 0.0075, 0.5)
    search.best(_refine_scoring(343.0, []), floor, cache)
    assert search.speed_of_sound == pytest.approx(343.0)
    search.best(_refine_scoring(400.0, []), floor, cache)      # beyond +3 %: the last step
    assert search.speed_of_sound == pytest.approx(343.0 * 1.03)
    empty = search.best(lambda view, c: [], floor, cache)
    assert empty == [] and search.speed_of_sound is not None


def test_a_view_reads_the_shared_tables_at_its_own_speed():
    floor = FloorReflection(speed_of_sound=343.0)
    search = SpeedSearch(343.0, 0.03, 0.03, None)
    calls = []
    search.best(_refine_scoring(343.0, calls), floor, EnergyCache(None))
    view = [v for speed, v, _ in calls if speed > 350.0][0]
    lookup = SimpleNamespace(pos_a=np.array([0.0, 0.0, 1.0]), pos_b=np.array([1.0, 0.0, 1.0]),
                             max_delay=1.0 / 343.0, n_table=101)
    table = np.zeros(101)
    table[75] = 1.0                  # the delay of a 0.5 m path difference at 343 m/s
    floor.add([(lookup, table)])     # added after the view was made
    point = np.array([[0.25, 0.0, 1.0]])   # |p - b| - |p - a| = 0.5 m
    assert view.n_geometries == 1
    assert floor.energy(point)[0] == 1.0 and view.energy(point)[0] == 0.0   # 3 % faster: entry 74


def test_air_settings_relate_step_and_range():
    with pytest.raises(ValueError, match='speed_step 0.05 exceeds speed_range 0.03'):
        AirSettings(speed_step=0.05)
    assert AirSettings().estimate_speed is False
