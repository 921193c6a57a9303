# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""acoustics.evidence_autosave: restore once the frame is known, save what changed, report refused files."""

import numpy as np

from dynarray_ros.acoustics.evidence_autosave import EvidenceAutosave
from dynarray_ros.acoustics.evidence_grid import EvidenceGrid
from dynarray_ros.core.diagnostics import Diagnostics
from dynarray_ros.core.spatial_grid import GridSpec


def _grid():
    return GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.25)


def _keeper(path, evidence):
    log = []
    keeper = EvidenceAutosave(str(path), evidence, Diagnostics('test'), lambda *entry: log.append(entry))
    return keeper, log


def test_saves_only_changes_and_restores(tmp_path):
    path = tmp_path / 'grid.npz'
    ev = EvidenceGrid(_grid())
    keeper, log = _keeper(path, ev)
    keeper.restore('odom')
    assert keeper.diag.values['persistence'] == 'absent'
    keeper.save(final=True)
    assert not path.exists()                       # nothing learnt: no empty file over a missing one
    ev.update(np.random.default_rng(0).normal(size=ev.grid.n_cells))
    keeper.save(final=True)
    assert path.exists() and keeper.diag.counters['evidence saves'] == 1 and log[-1][0] == 'info'
    keeper.save()
    assert keeper.diag.counters['evidence saves'] == 1  # unchanged: not written again
    keeper.save_when_due(period_s=3600.0)
    assert keeper.diag.counters['evidence saves'] == 1
    fresh = EvidenceGrid(_grid())
    other, _ = _keeper(path, fresh)
    other.restore('odom')
    np.testing.assert_array_equal(fresh.log_odds, ev.log_odds)
    other.save()
    assert 'evidence saves' not in other.diag.counters  # restored and unchanged


def test_a_corrupt_file_is_refused_and_reported(tmp_path):
    path = tmp_path / 'grid.npz'
    path.write_bytes(b'not a grid')
    keeper, log = _keeper(path, EvidenceGrid(_grid()))
    keeper.restore('odom')
    assert keeper.diag.counters['saved grid refused'] == 1 and log[-1][0] == 'warning'
    disabled, _ = _keeper('', EvidenceGrid(_grid()))
    disabled.restore('odom')
    disabled.save(final=True)
    assert disabled.diag.counters == {}


def test_nothing_is_saved_before_the_restore_and_the_frame_is_recorded(tmp_path):
    path = tmp_path / 'grid.npz'
    ev = EvidenceGrid(_grid())
    keeper, _ = _keeper(path, ev)
    ev.update(np.random.default_rng(1).normal(size=ev.grid.n_cells))
    keeper.save(final=True)
    assert not path.exists()                       # the frame is not known yet
    keeper.restore('map')
    keeper.save(final=True)
    assert path.exists()
    elsewhere, log = _keeper(path, EvidenceGrid(_grid()))
    elsewhere.restore('odom')
    assert elsewhere.diag.values['persistence'] == 'mismatched' and log[-1][0] == 'warning'
    assert "saved in world frame 'map', the poses are in 'odom'" in log[-1][1]
    assert elsewhere.diag.counters['saved grid refused'] == 1
