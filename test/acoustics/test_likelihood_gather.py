# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The sparse-matrix likelihood gather: the bits of the per-pair take-and-add loop, column refreshes."""

import numpy as np
import pytest

from dynarray_ros.acoustics.likelihood_gather import LikelihoodGather, MIN_THREAD_CELLS

N_CELLS = 3 * MIN_THREAD_CELLS + 123      # room for three row blocks, and a ragged last one


def _pairs(rng, sizes, dtype=np.uint16):
    tables = [rng.normal(size=n).astype(np.float32) for n in sizes]
    indices = [rng.integers(0, n, N_CELLS).astype(dtype) for n in sizes]
    return tables, indices


def _reference(tables, indices):
    """The per-pair loop the gather replaces: float32 take, then add pair by pair."""
    acc = np.take(tables[0], indices[0])
    for table, index in zip(tables[1:], indices[1:]):
        acc += np.take(table, index)
    return acc


def _packet(gather, tables, indices):
    out = np.empty(N_CELLS, dtype=np.float32)
    gather.use(indices, [t.size for t in tables])
    assert gather(tables, out) is out
    assert out.tobytes() == _reference(tables, indices).tobytes()
    return gather.last_path


@pytest.mark.parametrize('threads', [1, 2, 3])
def test_gather_has_the_bits_of_the_per_pair_loop(threads):
    rng = np.random.default_rng(1)
    tables, indices = _pairs(rng, [2000, 32000, 2224, 65535, 40])
    gather = LikelihoodGather(N_CELLS, threads)
    assert gather.threads == threads
    # new lookups: pair by pair; the same lookups again: the columns are written and the matrix used
    assert _packet(gather, tables, indices) == 'pairs'
    for _ in range(2):
        tables = [rng.normal(size=t.size).astype(np.float32) for t in tables]
        assert _packet(gather, tables, indices) == 'matrix'
    assert gather.n_rebuilds == 1


def test_rebuilt_pair_waits_for_a_second_packet_and_new_sets_rebuild():
    rng = np.random.default_rng(2)
    tables, indices = _pairs(rng, [3000, 3000, 2500])
    gather = LikelihoodGather(N_CELLS, threads=2)
    assert [_packet(gather, tables, indices) for _ in range(2)] == ['pairs', 'matrix']
    # pair 1 rebuilt (a new index array, a shorter table) in two packets running: a moving microphone
    for _ in range(2):
        indices[1] = rng.integers(0, 1800, N_CELLS).astype(np.uint16)
        tables[1] = rng.normal(size=1800).astype(np.float32)
        assert _packet(gather, tables, indices) == 'pairs'
    # it stays: its column is written, in every row block
    assert _packet(gather, tables, indices) == 'matrix'
    # two pairs apart rebuilt at once (two runs of columns), then staying
    for p in (0, 2):
        indices[p] = rng.integers(0, tables[p].size, N_CELLS).astype(np.uint16)
    assert [_packet(gather, tables, indices) for _ in range(3)] == ['pairs', 'matrix', 'matrix']
    assert gather.n_rebuilds == 1
    # a longer table than the stride, then another number of pairs: the matrix is allocated afresh
    indices[0] = rng.integers(0, 9000, N_CELLS).astype(np.uint32)
    tables[0] = rng.normal(size=9000).astype(np.float32)
    assert [_packet(gather, tables, indices) for _ in range(2)] == ['pairs', 'matrix']
    assert gather.n_rebuilds == 2
    assert [_packet(gather, tables[:2], indices[:2]) for _ in range(2)] == ['pairs', 'matrix']
    assert gather.n_rebuilds == 3
    assert gather.nbytes() >= N_CELLS * 2 * 8


def test_small_grids_use_one_thread():
    assert LikelihoodGather(MIN_THREAD_CELLS - 1, threads=4).threads == 1
    assert LikelihoodGather(2 * MIN_THREAD_CELLS, threads=4).threads == 2
