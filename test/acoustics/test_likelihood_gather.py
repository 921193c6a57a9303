# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The compiled likelihood gather: the bits of the per-pair take-and-add loop, and its checks of bad input."""

import numpy as np
import pytest

from dynarray_ros.acoustics import gather_loops
from dynarray_ros.acoustics.likelihood_gather import (CellRowGather, LikelihoodGather, MIN_THREAD_CELLS,
                                                      MIN_THREAD_LOOKUPS)

N_CELLS = 3 * MIN_THREAD_CELLS + 123      # room for three cell ranges, and a ragged last one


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


@pytest.mark.parametrize('threads', [1, 2, 3])
def test_gather_has_the_bits_of_the_per_pair_loop(threads):
    rng = np.random.default_rng(1)
    # enough pairs for three threads' worth of lookups
    tables, indices = _pairs(rng, [2000, 32000, 2224, 65535, 40] + [300] * 60)
    # a long table with uint32 indices between uint16 ones: both kinds, and an odd pair out of the twos
    tables.insert(2, rng.normal(size=90000).astype(np.float32))
    indices.insert(2, rng.integers(0, 90000, N_CELLS).astype(np.uint32))
    assert N_CELLS * len(tables) >= 3 * MIN_THREAD_LOOKUPS
    gather = LikelihoodGather(N_CELLS, threads)
    assert gather.threads == threads
    for _ in range(3):
        _packet(gather, tables, indices)
        tables = [rng.normal(size=t.size).astype(np.float32) for t in tables]
    assert gather.last_threads == threads
    # few lookups: one thread, whatever the setting
    _packet(gather, tables[:6], indices[:6])
    assert gather.last_threads == 1


def test_a_rebuilt_pair_and_new_sets_of_pairs_are_gathered_at_once():
    rng = np.random.default_rng(2)
    tables, indices = _pairs(rng, [3000, 3000, 2500])
    gather = LikelihoodGather(N_CELLS, threads=2)
    _packet(gather, tables, indices)
    # pair 1 rebuilt (a new index array, a shorter table) packet after packet: a moving microphone
    for _ in range(2):
        indices[1] = rng.integers(0, 1800, N_CELLS).astype(np.uint16)
        tables[1] = rng.normal(size=1800).astype(np.float32)
        _packet(gather, tables, indices)
    # a longer table with uint32 indices, then another number of pairs
    indices[0] = rng.integers(0, 90000, N_CELLS).astype(np.uint32)
    tables[0] = rng.normal(size=90000).astype(np.float32)
    _packet(gather, tables, indices)
    _packet(gather, tables[:2], indices[:2])
    assert gather.nbytes() == 4 * (90000 + 1800)


def test_indices_beyond_their_tables_and_malformed_arrays_are_refused():
    rng = np.random.default_rng(3)
    tables, indices = _pairs(rng, [300, 400])
    gather = LikelihoodGather(N_CELLS)
    with pytest.raises(ValueError, match='points at entry'):
        gather.use(indices, [300, 399])               # pair 1 holds entries up to 399
    with pytest.raises(ValueError, match='shape'):
        gather.use([indices[0][:-1], indices[1]], [300, 400])
    with pytest.raises(TypeError, match='uint16 or uint32'):
        gather.use([indices[0].astype(np.int64), indices[1]], [300, 400])
    with pytest.raises(ValueError, match='table sizes'):
        gather.use(indices, [300])
    gather.use(indices, [300, 400])
    out = np.empty(N_CELLS, dtype=np.float32)
    with pytest.raises(ValueError, match='expected'):
        gather([tables[0], tables[1][:-1]], out)      # shorter than given to use
    with pytest.raises(ValueError, match='2 pairs'):
        gather(tables[:1], out)
    with pytest.raises(TypeError, match='float32'):
        gather(tables, np.empty(N_CELLS))
    with pytest.raises(ValueError, match='fewer than stop'):
        gather(tables, np.empty(N_CELLS - 1, dtype=np.float32))
    # good packets before and after the refused calls give the right sums
    gather(tables, out)
    assert out.tobytes() == _reference(tables, indices).tobytes()


def test_compiled_loop_sums_the_range_it_is_given_and_checks_its_buffers():
    rng = np.random.default_rng(6)
    tables, indices = _pairs(rng, [500, 70, 9])
    out = np.full(N_CELLS, -7.0, dtype=np.float32)
    gather_loops.sum_lookups(tables, indices, out, 1000, 3000)
    assert np.all(out[:1000] == -7.0) and np.all(out[3000:] == -7.0)
    assert out[1000:3000].tobytes() == _reference(tables, [i[1000:3000] for i in indices]).tobytes()
    gather_loops.sum_lookups([], [], out, 0, N_CELLS)             # no pairs: zeros
    assert np.all(out == 0.0)
    with pytest.raises(ValueError, match='start'):
        gather_loops.sum_lookups(tables, indices, out, 10, 5)
    with pytest.raises(ValueError, match='index arrays'):
        gather_loops.sum_lookups(tables, indices[:2], out, 0, 10)
    with pytest.raises(ValueError, match='fewer than stop'):
        gather_loops.sum_lookups(tables, [i[:10] for i in indices], out, 0, 11)
    with pytest.raises(TypeError, match='float32'):
        gather_loops.sum_lookups([t.astype(float) for t in tables], indices, out, 0, 10)
    with pytest.raises(ValueError, match='contiguous'):
        gather_loops.sum_lookups(tables, indices, out[::2], 0, 10)    # not contiguous
    with pytest.raises(TypeError, match='int32'):
        gather_loops.sum_rows(tables[0], np.zeros((4, 2), dtype=np.int64), out)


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
    for _ in range(2):
        gather.use(indices, [t.size for t in tables])
        slots = gather.table_slots()
        assert [s.size for s in slots] == [t.size for t in tables]
        for slot, table in zip(slots, tables):
            slot[:] = table
        gather(slots, out)
        assert out.tobytes() == _reference(tables, indices).tobytes()


def test_cell_rows_refuse_entries_beyond_the_stride_and_tables_too_short_for_them():
    rng = np.random.default_rng(7)
    sizes = [300, 50]
    tables = [rng.normal(size=n).astype(np.float32) for n in sizes]
    gather = CellRowGather(2)
    gather.widen(300)
    with pytest.raises(ValueError, match='widen first'):
        gather.append(np.array([[1, 2], [3, 300]]))
    rows = np.array([[1, 299, 5], [3, 49, 7]])
    gather.append(rows)
    with pytest.raises(ValueError, match='widen first'):
        gather.rewrite([1], np.array([[0, -1, 2]]))
    with pytest.raises(ValueError, match='entry 299'):
        gather([tables[0][:299], tables[1]])
    # the cell holding entry 299 dropped: the bound is recomputed, and the shorter table is fine
    gather.keep(np.array([True, False, True]))
    assert gather([tables[0][:299], tables[1]]).tobytes() == _row_reference(
        [tables[0][:299], tables[1]], rows[:, [0, 2]]).tobytes()
    with pytest.raises(ValueError, match='2 pairs'):
        gather(tables[:1])


def test_a_writable_index_array_is_checked_again_on_every_use():
    """An array changed in place after its check cannot make the loop read beyond its table."""
    rng = np.random.default_rng(8)
    tables, indices = _pairs(rng, [300, 400])
    gather = LikelihoodGather(N_CELLS)
    gather.use(indices, [300, 400])
    indices[1][5] = 400                             # past the end of its table, in place
    with pytest.raises(ValueError, match='points at entry 400'):
        gather.use(indices, [300, 400])
    indices[1][5] = 0
    frozen = [i.copy() for i in indices]
    for index in frozen:
        index.setflags(write=False)                 # as the lookup cache hands them over
    _packet(gather, tables, frozen)
    _packet(gather, tables, frozen)


def test_the_lookup_cache_hands_over_read_only_index_arrays():
    from dynarray_ros.acoustics.spatial_likelihood import SpatialLikelihood
    from dynarray_ros.core.spatial_grid import GridSpec
    sl = SpatialLikelihood(GridSpec([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.1), 16000.0, 343.0)
    frames = np.random.default_rng(9).normal(size=(2, 1024))
    sl.compute(frames, ['a', 'b'], np.array([[0.2, 0.5, 0.5], [0.8, 0.5, 0.5]]))
    entry, _ = sl.last_pair_tables[0]
    assert not entry.index.flags.writeable
    with pytest.raises(ValueError, match='read-only'):
        entry.index[0] = 0
