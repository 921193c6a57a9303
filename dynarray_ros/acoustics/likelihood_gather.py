# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The likelihood gather: each cell's sum of its pairs' table entries, in one compiled loop.

``SpatialLikelihood`` caches, for every pair, the index of each cell's entry in the pair's stacked
delay table (uint16, or uint32 for tables longer than 65 536 entries).  The likelihood of a packet is
``L[i] = sum_p T_p[index_p[i]]``.  numpy spends most of a ``take`` on per-element work, not memory, so
the sum is one C loop over all pairs (``gather_loops.c``, built with the package): cells in blocks of
1024 whose partial sums stay in L1, each pair's index array read once and in order.  It reads the cached
indices themselves, 2 bytes per cell and pair: nothing is copied or rewritten when a microphone moves,
and no matrix is held beside them.  On case (a) of ``bench/bench_core.py`` (108 000 cells x 6 pairs) the
loop took 0.18 ms where a CSR product over the same lookups (scipy's ``csr_matvec``, 8 bytes per cell and
pair) took 0.39 ms, on the same machine in the same run.

Same bits: every cell adds float32 values in pair order starting from 0, as a numpy ``take`` and ``add``
per pair does (``0 + a == a`` but for the sign of a zero); ``test_likelihood_gather`` checks it.

Safety: the loop does not check entries (a check in it halves its speed), so ``use`` checks each index
array's largest entry against its table's length, once per array (the lookup cache makes a new, read-only
array when it rebuilds a pair, so arrays are recognised by identity; a writable one is checked on every
call), and refuses a table too short for it.

With ``threads`` > 1 the cells are split into that many ranges summed at once on a thread pool (the loop
releases the GIL); every cell is the same computation, so the result is the same.  ``table_slots`` gives
one array per pair to write its stacked table into (``level_stack``), kept between packets.
"""

from concurrent.futures import ThreadPoolExecutor
import weakref

import numpy as np

from dynarray_ros.acoustics.compiled_loops import gather_loops

# a range of a threaded gather gets at least this many cells: below it the hand-over costs more
MIN_THREAD_CELLS = 16384
#: ... and at least this many lookups (cells x pairs): handing a range to another thread costs about 50 us,
#: the loop sums about 3 lookups per ns, so a second thread slowed case (a) of bench_core (648 000 lookups,
#: 0.21 -> 0.30 ms) and sped up its case (b) blocks (3 million lookups, 2.5 -> 2.1 ms)
MIN_THREAD_LOOKUPS = 1_000_000
#: index dtypes the compiled loop reads
INDEX_DTYPES = (np.dtype(np.uint16), np.dtype(np.uint32))


def _largest_entry(index):
    """Return the largest entry of an index array (n,) uint16 / uint32, -1 when empty."""
    if index.dtype not in INDEX_DTYPES or index.ndim != 1 or not index.flags.c_contiguous:
        raise TypeError(f'index arrays must be contiguous 1-D uint16 or uint32, got {index.dtype} '
                        f'{index.shape}')
    return int(index.max()) if index.size else -1


class LikelihoodGather:
    """
    ``out[i] = sum_p tables[p][index_p[i]]`` for the pairs of the last ``use`` call (module docstring).

    Parameters
    ----------
    n_cells : int
        Cells of the grid (the length of every index array).
    threads : int
        Cell ranges summed at once at most (1: the calling thread only); a packet uses fewer where its
        ranges would hold under ``MIN_THREAD_LOOKUPS`` lookups (``last_threads`` says how many).

    """

    def __init__(self, n_cells, threads=1):
        self.n_cells = int(n_cells)
        self.threads = max(1, min(int(threads), self.n_cells // MIN_THREAD_CELLS))
        self._indices = []
        self._checked = []          # (index array, its largest entry) per pair, by identity
        self._sizes = []
        self._slots = []
        self._pool = None
        self.last_threads = 0

    def nbytes(self):
        """Bytes held beside the cached indices: the pairs' table slots."""
        return int(sum(s.nbytes for s in self._slots))

    def use(self, indices, sizes):
        """
        Gather these pairs next: ``indices`` (n_cells,) uint16 / uint32 arrays, ``sizes`` their tables' sizes.

        Raises ``ValueError`` when an index array has the wrong length or an entry beyond its table.
        """
        indices = list(indices)
        sizes = [int(n) for n in sizes]
        if len(sizes) != len(indices):
            raise ValueError(f'{len(indices)} index arrays for {len(sizes)} table sizes')
        checked = []
        for p, index in enumerate(indices):
            if p < len(self._checked) and self._checked[p][0] is index and not index.flags.writeable:
                checked.append(self._checked[p])
                continue
            index = np.asarray(index)
            if index.shape != (self.n_cells,):
                raise ValueError(f'index array {p} has shape {index.shape}, expected ({self.n_cells},)')
            checked.append((indices[p], _largest_entry(index)))
        for p, ((_, largest), size) in enumerate(zip(checked, sizes)):
            if largest >= size:
                raise ValueError(f'index array {p} points at entry {largest} of a table of {size}')
        self._checked, self._indices = checked, [c[0] for c in checked]
        if sizes != self._sizes:
            self._sizes = sizes
            self._slots = [np.empty(n, dtype=np.float32) for n in sizes]

    def table_slots(self):
        """
        Return an array per pair of the last ``use``, (size_p,) float32, to write its table into.

        Kept between packets while the sizes stay; ``__call__`` takes them (or any other tables) as they are.
        """
        return self._slots

    def _tables(self, tables):
        tables = list(tables)
        if len(tables) != len(self._indices):
            raise ValueError(f'{len(tables)} tables for {len(self._indices)} pairs')
        for p, (table, size) in enumerate(zip(tables, self._sizes)):
            if table is self._slots[p]:
                continue
            table = np.ascontiguousarray(table, dtype=np.float32)
            if table.shape != (size,):
                raise ValueError(f'table {p} has shape {table.shape}, expected ({size},) as given to use')
            tables[p] = table
        return tables

    def __call__(self, tables, out):
        """Write the gather of ``tables`` (float32, one per ``use`` pair) into ``out`` (n_cells,) float32."""
        tables = self._tables(tables)
        threads = max(1, min(self.threads, self.n_cells * len(tables) // MIN_THREAD_LOOKUPS))
        self.last_threads = threads
        if threads == 1:
            gather_loops.sum_lookups(tables, self._indices, out, 0, self.n_cells)
            return out
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix='likelihood_gather')
            weakref.finalize(self, self._pool.shutdown, wait=False)
        e = np.linspace(0, self.n_cells, threads + 1).astype(int)
        jobs = [self._pool.submit(gather_loops.sum_lookups, tables, self._indices, out, int(a), int(b))
                for a, b in zip(e[1:-1], e[2:])]
        gather_loops.sum_lookups(tables, self._indices, out, int(e[0]), int(e[1]))
        for job in jobs:
            job.result()
        return out


class CellRowGather:
    """
    ``out[i] = sum_p tables[p][rows[p, i]]`` for a set of cells that grows and shrinks, in one compiled loop.

    The coarse-to-fine likelihood's refined cells: their rows (each cell's entry in each pair's stacked
    table) are kept here as entries ``p * stride + row`` of one table vector (int32, one row per cell, its
    pairs in order), appended, compacted or rewritten per pair in place, so a packet's gather is one loop
    over the held rows (``gather_loops.sum_rows``: the same float32 sums, in pair order, as a ``take`` and
    an ``add`` per pair).  ``stride`` only grows: the tables' lengths change with the levels in use.  The
    loop reads the entries unchecked; ``row_bound`` is checked against the tables' lengths on every call.
    """

    def __init__(self, n_pairs):
        self.n_pairs = int(n_pairs)
        self.stride = 0
        self.size = 0                       # cells held
        self._cols = np.zeros((0, self.n_pairs), dtype=np.int32)
        self._x = np.zeros(0, dtype=np.float32)
        self._sizes, self._slots = None, []
        self._bound = np.zeros(self.n_pairs, dtype=np.intp)
        self._exact_bound = True

    def nbytes(self):
        """Bytes held by the columns and the table vector."""
        return int(self._cols.nbytes + self._x.nbytes)

    def _offsets(self, pairs=None):
        p = np.arange(self.n_pairs, dtype=np.int32) if pairs is None else np.asarray(pairs, dtype=np.int32)
        return p * np.int32(self.stride)

    def widen(self, stride):
        """Make room for tables of up to ``stride`` entries (the held columns are moved along)."""
        stride = int(stride)
        if stride <= self.stride:
            return
        if self.size:
            self._cols[:self.size] += np.arange(self.n_pairs, dtype=np.int32) * np.int32(stride - self.stride)
        self.stride = stride
        self._x = np.zeros(self.n_pairs * stride, dtype=np.float32)
        self._sizes, self._slots = None, []

    def keep(self, kept):
        """Keep the held cells where ``kept`` (bool (size,)) is True, in order."""
        m = int(np.count_nonzero(kept))
        self._cols[:m] = self._cols[:self.size][kept]
        self.size = m
        self._exact_bound = False

    def append(self, rows):
        """Append cells of ``rows`` (n_pairs, k) table entries (after ``widen`` to their tables' lengths)."""
        n, m = self.size, self.size + rows.shape[1]
        if rows.shape[1] and (rows.min() < 0 or rows.max() >= self.stride):
            raise ValueError(f'rows must lie in [0, {self.stride}) (widen first)')
        if m > self._cols.shape[0]:        # grown by doubling: appending copies nothing as a rule
            cols = np.empty((max(2 * self._cols.shape[0], m), self.n_pairs), dtype=np.int32)
            cols[:n] = self._cols[:n]
            self._cols = cols
        np.add(rows.T, self._offsets(), out=self._cols[n:m], casting='unsafe')
        if rows.shape[1]:
            np.maximum(self._bound, rows.max(axis=1), out=self._bound)
        self.size = m

    def rewrite(self, pairs, rows):
        """Replace the entries of ``pairs`` (list) of every held cell with ``rows`` (len(pairs), size)."""
        if rows.size and (rows.min() < 0 or rows.max() >= self.stride):
            raise ValueError(f'rows must lie in [0, {self.stride}) (widen first)')
        self._cols[:self.size, pairs] = rows.T + self._offsets(pairs)
        if self.size:
            self._bound[pairs] = rows.max(axis=1)

    def row_bound(self):
        """
        Return an upper bound (n_pairs,) of each pair's largest held table entry (no pass over the cells).

        Exact after appends and rewrites; ``keep`` leaves it as it was (dropped cells can only lower it).
        """
        return self._bound.copy()

    def table_slots(self, sizes):
        """Return views (sizes[p],) of the table vector to write each pair's table into (read by a call)."""
        sizes = [int(n) for n in sizes]
        if sizes != self._sizes:
            self._sizes = sizes
            self._slots = [self._x[p * self.stride:p * self.stride + n] for p, n in enumerate(sizes)]
        return self._slots

    def _check_bound(self, sizes):
        """Refuse tables shorter than a held entry needs (the compiled loop reads entries unchecked)."""
        sizes = np.asarray(sizes)
        if np.all(self._bound < sizes):
            return
        if not self._exact_bound and self.size:      # dropped cells may have held the largest entries
            self._bound = (self._cols[:self.size].max(axis=0) - self._offsets()).astype(np.intp)
            self._exact_bound = True
        bad = np.flatnonzero(self._bound >= sizes)
        if bad.size:
            p = int(bad[0])
            raise ValueError(f'pair {p}: a held cell points at entry {self._bound[p]} of a table of '
                             f'{sizes[p]}')

    def __call__(self, tables):
        """Gather (size,) float32 of the held cells from ``tables`` (one per pair, ``table_slots`` or not)."""
        if len(tables) != self.n_pairs:
            raise ValueError(f'{len(tables)} tables for {self.n_pairs} pairs')
        if not self.size:
            return np.zeros(0, dtype=np.float32)
        sizes = []
        for p, table in enumerate(tables):
            if table.size > self.stride:
                raise ValueError(f'table {p} has {table.size} entries, more than the stride {self.stride}')
            if p >= len(self._slots) or table is not self._slots[p]:
                self._x[p * self.stride:p * self.stride + table.size] = table
            sizes.append(table.size)
        self._check_bound(sizes)
        out = np.empty(self.size, dtype=np.float32)
        gather_loops.sum_rows(self._x, self._cols[:self.size], out)
        return out
