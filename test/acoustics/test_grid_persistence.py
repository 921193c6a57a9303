# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Evidence grid persistence: round trip, atomic replace, and every refused file is set aside."""

import io
import json
import os
import pickle
import zipfile

import numpy as np
import pytest

from dynarray_ros.acoustics import grid_persistence as gp
from dynarray_ros.acoustics.evidence_grid import EvidenceGrid
from dynarray_ros.core.spatial_grid import GridSpec


def _grid(res=0.25):
    return GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), res)


def _evidence_with_data(seed=0):
    ev = EvidenceGrid(_grid())
    rng = np.random.default_rng(seed)
    for _ in range(5):
        ev.update(rng.normal(size=ev.grid.n_cells))
    return ev


def _aside(tmp_path, kind):
    return sorted(p.name for p in tmp_path.iterdir() if f'.{kind}-' in p.name)


def test_round_trip_restores_evidence_and_counts(tmp_path):
    ev = _evidence_with_data()
    path = gp.save_evidence(tmp_path / 'grid.npz', ev, 'odom')
    fresh = EvidenceGrid(_grid())
    res = gp.load_evidence(path, fresh, 'odom')
    assert res.status == gp.LOADED and res.loaded
    np.testing.assert_array_equal(fresh.log_odds, ev.log_odds)
    assert fresh.n_updates == ev.n_updates == 5 and res.n_updates == 5
    # continuing after the restore is the same as never having stopped
    x = np.random.default_rng(9).normal(size=ev.grid.n_cells)
    ev.update(x)
    fresh.update(x)
    np.testing.assert_allclose(fresh.log_odds, ev.log_odds)
    # no temporary files are left behind
    assert [p.name for p in tmp_path.iterdir()] == ['grid.npz']


def test_absent_file_is_a_fresh_start(tmp_path):
    ev = EvidenceGrid(_grid())
    res = gp.load_evidence(tmp_path / 'none.npz', ev, 'odom')
    assert res.status == gp.ABSENT and not ev.log_odds.any()


def test_save_replaces_atomically_and_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / 'grid.npz'
    first = _evidence_with_data(1)
    gp.save_evidence(path, first, 'odom')
    second = _evidence_with_data(2)

    def broken_savez(f, **arrays):
        f.write(b'partial garbage')
        raise OSError(28, 'No space left on device')

    monkeypatch.setattr(gp.np, 'savez', broken_savez)
    with pytest.raises(gp.PersistError, match='No space left'):
        gp.save_evidence(path, second, 'odom')
    monkeypatch.undo()
    restored = EvidenceGrid(_grid())
    assert gp.load_evidence(path, restored, 'odom').loaded
    np.testing.assert_array_equal(restored.log_odds, first.log_odds)
    assert [p.name for p in tmp_path.iterdir()] == ['grid.npz']


def test_save_refuses_missing_directory(tmp_path):
    with pytest.raises(gp.PersistError, match='does not exist'):
        gp.save_evidence(tmp_path / 'no' / 'grid.npz', _evidence_with_data(), 'odom')


def test_other_grid_is_mismatched_and_set_aside(tmp_path):
    path = gp.save_evidence(tmp_path / 'grid.npz', _evidence_with_data(), 'odom')
    other = EvidenceGrid(GridSpec(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]), 0.5))
    res = gp.load_evidence(path, other, 'odom')
    assert res.status == gp.MISMATCHED
    assert 'resolution' in res.message or 'shape' in res.message
    assert not path.exists() and res.set_aside.exists() and _aside(tmp_path, 'mismatched')
    assert not other.log_odds.any()


def test_a_grid_saved_in_another_world_frame_is_refused_with_the_reason(tmp_path):
    saved = _evidence_with_data()
    path = gp.save_evidence(tmp_path / 'grid.npz', saved, 'odom')
    here = EvidenceGrid(_grid())
    res = gp.load_evidence(path, here, 'map')
    assert res.status == gp.MISMATCHED and not res.loaded
    assert "saved in world frame 'odom', the poses are in 'map'" in res.message
    assert not here.log_odds.any() and here.n_updates == 0
    assert not path.exists() and _aside(tmp_path, 'mismatched')
    res.set_aside.rename(path)                     # back in its own frame it loads
    again = EvidenceGrid(_grid())
    assert gp.load_evidence(path, again, 'odom').loaded
    np.testing.assert_array_equal(again.log_odds, saved.log_odds)


def test_a_file_without_a_world_frame_is_mismatched(tmp_path):
    path = gp.save_evidence(tmp_path / 'grid.npz', _evidence_with_data(), 'odom')
    _rewrite(path, {'format_version': 1, 'world_frame': None})
    res = gp.load_evidence(path, EvidenceGrid(_grid()), 'odom')
    assert res.status == gp.MISMATCHED and 'format version 1' in res.message


def _rewrite(path, header_update=None, log_odds=None, raw_header=None):
    with np.load(path, allow_pickle=False) as a:
        header = json.loads(str(a['header']))
        lo = a['log_odds']
    header.update(header_update or {})
    with open(path, 'wb') as f:
        np.savez(f, header=np.array(raw_header if raw_header is not None else json.dumps(header)),
                 log_odds=lo if log_odds is None else log_odds)


@pytest.mark.parametrize('damage, status, words', [
    ('flip_bit', gp.CORRUPT, 'checksum'),
    ('nan_with_checksum', gp.CORRUPT, 'NaN'),
    ('truncate', gp.CORRUPT, 'unreadable'),
    ('garbage', gp.CORRUPT, 'unreadable'),
    ('empty', gp.CORRUPT, 'unreadable'),
    ('wrong_magic', gp.CORRUPT, 'magic'),
    ('future_version', gp.MISMATCHED, 'version'),
    ('pickled_object', gp.CORRUPT, 'unreadable'),
    ('huge', gp.MISMATCHED, 'bytes'),
    ('negative_count', gp.CORRUPT, 'count'),
])
def test_damaged_files_are_refused_and_set_aside(tmp_path, damage, status, words):
    good = _evidence_with_data()
    path = gp.save_evidence(tmp_path / 'grid.npz', good, 'odom')
    if damage == 'flip_bit':
        with np.load(path, allow_pickle=False) as a:
            lo = a['log_odds'].copy()
        lo[7] += 1e-9
        _rewrite(path, log_odds=lo)
    elif damage == 'nan_with_checksum':
        lo = good.log_odds.copy()
        lo[3] = np.nan
        _rewrite(path, {'sha256': gp.hashlib.sha256(lo.astype('<f8').tobytes()).hexdigest()}, log_odds=lo)
    elif damage == 'truncate':
        data = path.read_bytes()
        path.write_bytes(data[:len(data) // 2])
    elif damage == 'garbage':
        path.write_bytes(os.urandom(4096))
    elif damage == 'empty':
        path.write_bytes(b'')
    elif damage == 'wrong_magic':
        _rewrite(path, {'magic': 'something else'})
    elif damage == 'future_version':
        _rewrite(path, {'format_version': 99})
    elif damage == 'pickled_object':
        # an object array needs pickle to load: it must be refused, never unpickled
        buf = io.BytesIO()
        np.save(buf, np.array([{'x': 1}], dtype=object), allow_pickle=True)
        with zipfile.ZipFile(path, 'w') as z:
            z.writestr('header.npy', buf.getvalue())
            z.writestr('log_odds.npy', pickle.dumps(good.log_odds))
    elif damage == 'huge':
        with open(path, 'ab') as f:
            f.write(b'\0' * (good.grid.n_cells * 8 + (1 << 17)))
    elif damage == 'negative_count':
        _rewrite(path, {'n_updates': -3})
    fresh = EvidenceGrid(_grid())
    res = gp.load_evidence(path, fresh, 'odom')
    assert res.status == status, res.message
    assert words in res.message
    assert not fresh.log_odds.any() and fresh.n_updates == 0
    assert not path.exists() and res.set_aside is not None and res.set_aside.exists()
    assert _aside(tmp_path, status)
    # the next save starts a fresh file and keeps the set-aside one
    gp.save_evidence(path, fresh, 'odom')
    assert gp.load_evidence(path, EvidenceGrid(_grid()), 'odom').loaded
    assert res.set_aside.exists()


def test_changed_sensor_model_loads_and_says_so(tmp_path):
    path = gp.save_evidence(tmp_path / 'grid.npz', _evidence_with_data(), 'odom')
    ev = EvidenceGrid(_grid(), forgetting=0.01)
    res = gp.load_evidence(path, ev, 'odom')
    assert res.loaded and 'forgetting' in res.message
