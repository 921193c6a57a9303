# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.geometry_monitor: verdicts when the microphones in use change or move."""

import numpy as np

from dynarray_ros.acoustics.geometry_monitor import GEOMETRY_MOVE, GeometryMonitor
from dynarray_ros.core.microphone import KnownMicrophone
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec(min=np.array([-2.0, -2.0, 0.0]), max=np.array([2.0, 2.0, 2.0]), resolution=0.2)


def _known(positions):
    return {n: KnownMicrophone(n, i, p) for i, (n, p) in enumerate(positions.items())}


def test_new_verdicts_only_when_the_set_or_the_geometry_changes():
    mon = GeometryMonitor(GRID, min_separation=0.02)
    square = {'a': [0, 0, 0.5], 'b': [1, 0, 0.5], 'c': [0, 1, 0.5], 'd': [0, 0, 1.5]}
    first = mon.check(list(square), _known(square))
    assert first.new and first.rank == 3 and first.in_use == ('a', 'b', 'c', 'd') and not first.warn
    assert mon.check(list(square), _known(square)) is None          # nothing changed
    nudged = dict(square, a=[0.5 * GEOMETRY_MOVE, 0, 0.5])
    assert mon.check(list(square), _known(nudged)) is None          # moved less than GEOMETRY_MOVE
    moved = dict(square, a=[2 * GEOMETRY_MOVE, 0, 0.5])
    again = mon.check(list(square), _known(moved))
    assert again is not None and not again.new                       # re-analysed, same verdict
    line = {'a': [0, 0, 0.5], 'b': [1, 0, 0.5], 'c': [2, 0, 0.5]}
    flat = mon.check(list(line), _known(line))
    assert flat.new and flat.rank == 1 and flat.warn


def test_too_few_microphones_and_counts():
    mon = GeometryMonitor(GRID, min_separation=0.02)
    one = mon.check(['a', 'b'], _known({'a': [0, 0, 0.5]}))
    assert one.new and one.warn and one.rank is None and 'nothing is resolvable' in one.text
    pair = {'a': [0, 0, 0.5], 'b': [0.001, 0, 0.5], 'c': [5.0, 5.0, 0.5]}
    check = mon.check(list(pair), _known(pair))
    assert check.new and check.counts == {'microphones outside the grid': 1, 'coincident microphone pairs': 1}
    moved = dict(pair, c=[5.0, 5.0, 0.5 + 2 * GEOMETRY_MOVE])
    assert mon.check(list(pair), _known(moved)).counts == {}         # same verdict: nothing to count
    assert np.isfinite(mon.min_separation)


def test_update_puts_verdicts_in_the_diagnostics():
    from dynarray_ros.core.diagnostics import Diagnostics
    diag = Diagnostics('test')
    mon = GeometryMonitor(GRID, min_separation=0.02)
    line = {'a': [0, 0, 0.5], 'b': [1, 0, 0.5], 'c': [2, 0, 0.5]}
    level, text = mon.update(list(line), _known(line), diag)
    assert level == 'warning' and text.startswith('microphones in use: a, b, c: ')
    assert diag.counters['geometry reports'] == 1 and diag.counters['geometry warnings'] == 1
    assert diag.values['geometry rank'] == '1'
    assert mon.update(list(line), _known(line), diag) is None and diag.counters['geometry reports'] == 1
    square = {'a': [0, 0, 0.5], 'b': [1, 0, 0.5], 'c': [0, 1, 0.5], 'd': [0, 0, 1.5]}
    assert mon.update(list(square), _known(square), diag)[0] == 'info'
    assert diag.counters['geometry reports'] == 2 and diag.counters['geometry warnings'] == 1
    bad = {'a': [0, 0, np.nan], 'b': [1, 0, 0.5]}
    level, text = mon.update(list(bad), _known(bad), diag)
    assert level == 'failed' and text.startswith('microphone geometry not analysed: ')
