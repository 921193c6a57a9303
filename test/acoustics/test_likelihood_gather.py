# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The sparse-matrix likelihood gather: the bits of the per-pair take-and-add loop, column refreshes."""

import numpy as np
import pytest

from dynarray_ros.acoustics.likelihood_gather import CellRowGather, LikelihoodGather, MIN_THREAD_CELLS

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


def _row_reference(tables, rows):
    """The per-pair loop over held cells: float32 take of each pair's rows, added pair by pair."""
    acc = np.take(tables[0], rows[0])
    for table, row in zip(tables[1:], rows[1:]):
        acc += np.take(table, row)
    return acc


def test_cell_rows_gather_follows_appends_compaction_rewrites_and_wider_tables():
    rng = np.random.default_rng(4)
    sizes = [3000, 500, 12000]
    tables = [rng.normal(size=n).astype(np.float32) for n in sizes]
    gather = CellRowGather(len(sizes))
    assert gather(tables).size == 0
    gather.widen(max(sizes))
    held = np.zeros((len(sizes), 0), dtype=np.intp)
    for k in (700, 1, 4000):                      # appends past the capacity, by doubling
        rows = np.stack([rng.integers(0, n, k) for n in sizes])
        gather.append(rows)
        held = np.concatenate([held, rows], axis=1)
        assert gather(tables).tobytes() == _row_reference(tables, held).tobytes()
    np.testing.assert_array_equal(gather.row_bound(), held.max(axis=1))
    kept = rng.random(held.shape[1]) < 0.6
    gather.keep(kept)
    held = held[:, kept]
    assert gather.size == held.shape[1]
    assert np.all(gather.row_bound() >= held.max(axis=1))
    assert gather(tables).tobytes() == _row_reference(tables, held).tobytes()
    # a pair's microphones moved: its rows rewritten, into a table longer than the stride so far
    tables[1] = rng.normal(size=20000).astype(np.float32)
    gather.widen(20000)
    held[1] = rng.integers(0, 20000, held.shape[1])
    gather.rewrite([1], held[[1]])
    assert gather.row_bound()[1] == held[1].max()
    assert gather(tables).tobytes() == _row_reference(tables, held).tobytes()
    # tables written into the gather's own slots are used where they are
    slots = gather.table_slots([t.size for t in tables])
    for slot, table in zip(slots, tables):
        slot[:] = table
    assert gather(slots).tobytes() == _row_reference(tables, held).tobytes()


def test_tables_written_into_the_slots_are_gathered_in_place():
    rng = np.random.default_rng(5)
    tables, indices = _pairs(rng, [2000, 3000])
    gather = LikelihoodGather(N_CELLS)
    out = np.empty(N_CELLS, dtype=np.float32)
    for _ in range(2):                           # pair by pair, then the matrix
        gather.use(indices, [t.size for t in tables])
        slots = gather.table_slots()
        assert [s.size for s in slots] == [t.size for t in tables]
        for slot, table in zip(slots, tables):
            slot[:] = table
        gather(slots, out)
        assert out.tobytes() == _reference(tables, indices).tobytes()
