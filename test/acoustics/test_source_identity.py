# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Persistent source ids: persist, new, vanish, rank swaps and two sources crossing."""

import numpy as np
import pytest

from dynarray_ros.acoustics.source_identity import SourceIdentities

COV = np.eye(3) * 0.05 ** 2


def _covs(n, c=COV):
    return np.repeat(c[None], n, axis=0)


def test_a_persisting_source_keeps_its_id_and_a_new_one_gets_the_next():
    ident = SourceIdentities(gate=3.0, keep=2)
    assert ident.assign([[1.0, 1.0, 1.0]], _covs(1)) == [1]
    rng = np.random.default_rng(0)
    for _ in range(20):  # jitter well inside the gate
        assert ident.assign([[1.0, 1.0, 1.0] + rng.normal(0, 0.02, 3)], _covs(1)) == [1]
    assert ident.assign([[1.0, 1.0, 1.0], [-1.0, 0.5, 1.2]], _covs(2)) == [1, 2]
    assert ident.assign([], _covs(0)) == []


def test_a_jump_beyond_the_gate_is_a_new_source():
    ident = SourceIdentities(gate=3.0, keep=0)
    ident.assign([[0.0, 0.0, 1.0]], _covs(1))
    # 0.25 m apart with sigma 0.05 m each: d = 0.25 / (0.05 sqrt 2) = 3.5 sigmas > 3
    assert ident.assign([[0.25, 0.0, 1.0]], _covs(1)) == [2]
    # a wide covariance takes the same step inside the gate
    wide = SourceIdentities(gate=3.0)
    wide.assign([[0.0, 0.0, 1.0]], _covs(1, np.eye(3) * 0.2 ** 2))
    assert wide.assign([[0.25, 0.0, 1.0]], _covs(1, np.eye(3) * 0.2 ** 2)) == [1]


def test_the_gate_uses_the_full_covariance():
    long_x = np.diag([0.3 ** 2, 0.02 ** 2, 0.02 ** 2])
    ident = SourceIdentities(gate=3.0, keep=0)
    ident.assign([[0.0, 0.0, 1.0]], _covs(1, long_x))
    assert ident.assign([[0.5, 0.0, 1.0]], _covs(1, long_x)) == [1]     # along the long axis: same
    assert ident.assign([[0.5, 0.3, 1.0]], _covs(1, long_x)) == [2]     # across it: another source


def test_a_vanished_source_keeps_its_id_for_keep_extractions_then_ids_are_not_reused():
    ident = SourceIdentities(gate=3.0, keep=2)
    a, b = [1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]
    assert ident.assign([a, b], _covs(2)) == [1, 2]
    assert ident.assign([a], _covs(1)) == [1]
    assert ident.assign([a], _covs(1)) == [1]
    assert ident.assign([a, b], _covs(2)) == [1, 2]      # back after two misses: same id
    for _ in range(3):
        ident.assign([a], _covs(1))
    assert ident.n_known == 1
    assert ident.assign([a, b], _covs(2)) == [1, 3]      # forgotten after three: a new id
    ident.reset()
    assert ident.n_known == 0
    assert ident.assign([b], _covs(1)) == [4]


def test_rank_order_swaps_keep_the_ids():
    ident = SourceIdentities()
    a, b, c = [1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [0.0, 1.5, 0.5]
    assert ident.assign([a, b, c], _covs(3)) == [1, 2, 3]
    assert ident.assign([c, a, b], _covs(3)) == [3, 1, 2]
    assert ident.assign([b, c, a], _covs(3)) == [2, 3, 1]


def test_two_sources_crossing_keep_their_ids_along_their_paths():
    ident = SourceIdentities(gate=3.0, keep=0)
    ranks = []
    for t in np.linspace(0.0, 1.0, 21):
        p = np.array([-1.0 + 2.0 * t, 0.1, 1.0])       # left to right
        q = np.array([1.0 - 2.0 * t, -0.1, 1.0])       # right to left, 0.2 m beside it
        order = [p, q] if t < 0.5 else [q, p]          # their rank order crosses half way
        ids = ident.assign(order, _covs(2, np.eye(3) * 0.03 ** 2))
        ranks.append(dict(zip(('p', 'q') if t < 0.5 else ('q', 'p'), ids)))
    assert all(r == {'p': 1, 'q': 2} for r in ranks)


def test_bad_arguments():
    with pytest.raises(ValueError):
        SourceIdentities(gate=0.0)
    with pytest.raises(ValueError):
        SourceIdentities(keep=-1)
    with pytest.raises(ValueError):
        SourceIdentities().assign([[0, 0, 0]], _covs(2))
