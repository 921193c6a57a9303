# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The likelihood gather as one sparse matrix-vector product: each cell's sum of its pairs' table entries.

``SpatialLikelihood`` caches, for every pair, the index of each cell's entry in the pair's stacked
delay table.  The likelihood of a packet is ``L[i] = sum_p T_p[index_p[i]]``.  Written as ``L = A x``
with ``x`` the pairs' tables laid end to end (pair ``p`` at ``p * stride``) and ``A`` a CSR matrix with
one 1 per cell and pair at column ``p * stride + index_p[i]``, the whole gather is one compiled loop over
the matrix (scipy's ``csr_matvec``) instead of one numpy ``take`` and one ``add`` per pair.  numpy spends
most of a ``take`` on per-element work, not memory; the CSR loop measured 2.3x faster on 28 pairs x
864 000 cells (``bench/bench_core.py`` prints both against the same run's references).

Same bits: a CSR row sums ``data * x[col]`` in column order starting from 0, and the columns of a row run
through the pairs in order, so with ``data = 1`` (exact products) and ``0 + a = a`` each cell adds the
same float32 values in the same order as the per-pair loop (``test_likelihood_gather`` checks it).

Memory: 8 bytes per cell and pair (an int32 column and a float32 one) beside the per-pair uint16 indices.
Moving microphones: a pair's column holds one int32 in every row of the matrix, so rewriting it is a
strided write; even copied a block of cells at a time, 13 pairs' columns of 864 000 cells take about
25 ms here, which a driving robot would pay on every packet.  So the matrix holds the lookups of the
last set that stayed unchanged for two packets: while a pair's lookup is new (rebuilt for this packet),
the packet is gathered pair by pair (``take`` and ``add``, the same bits), and the columns are written
when the same lookups come a second time.  A driving robot, whose microphones' pairs are rebuilt every
packet, stays on the per-pair gather; once it stands, the second packet writes the changed columns and
the matrix takes over.  ``last_path`` says which way the last packet went.  A new number of pairs, or a
table longer than the stride, allocates the matrix afresh (its first filling also faults its pages in:
about 0.4 s for 28 pairs x 864 000 cells on a loaded machine, once).  With ``threads`` > 1 the matrix's
cells are split into that many row blocks multiplied at once on a thread pool; every row is the same
computation, so the result is the same.  The pairs' tables are laid end to end in the matrix's table
vector; ``table_slots`` gives the part of each pair, so the stacked tables are written there directly
(``level_stack``) rather than copied in per packet.

``CellRowGather`` is the same product for a set of cells that changes from packet to packet (the
coarse-to-fine likelihood's refined cells): their columns are appended, compacted or rewritten per pair
in place, and the product is one ``csr_matvec`` over the held rows (measured 0.5 against 0.9 ms for a
``take`` and an ``add`` per pair on 28 000 cells x 28 pairs).
"""

from concurrent.futures import ThreadPoolExecutor
import weakref

import numpy as np
import scipy.sparse

# a row block of a threaded product gets at least this many cells: below it the hand-over costs more
MIN_THREAD_CELLS = 16384
# cells per block when columns are copied into the matrix: the block's rows stay in cache meanwhile
_TRANSPOSE_CELLS = 8192


class LikelihoodGather:
    """
    ``out[i] = sum_p tables[p][index_p[i]]`` for the pairs of the last ``use`` call, as ``A @ x``.

    Parameters
    ----------
    n_cells : int
        Cells of the grid (rows of the matrix).
    threads : int
        Row blocks multiplied at once (1: the calling thread only).

    """

    def __init__(self, n_cells, threads=1):
        self.n_cells = int(n_cells)
        self.threads = max(1, min(int(threads), self.n_cells // MIN_THREAD_CELLS))
        self.n_rebuilds = 0
        self._written = []         # the per-pair index arrays the columns were written from
        self._previous = []        # the index arrays of the last call
        self._pairwise = False
        self._buf = None
        self.last_path = None
        self._stride = 0
        self._matrix = None
        self._blocks = []
        self._edges = None
        self._x = None
        self._sizes, self._slots = None, []
        self._pool = None

    def nbytes(self):
        """Bytes held by the matrix and the table vector."""
        if self._matrix is None:
            return 0
        m = self._matrix
        return int(m.data.nbytes + m.indices.nbytes + m.indptr.nbytes + self._x.nbytes)

    def use(self, indices, sizes):
        """
        Gather these pairs next: ``indices`` (n_cells,) int arrays, ``sizes`` their tables' lengths.

        Index arrays are compared by identity (the lookup cache makes a new array when it rebuilds a
        pair).  The matrix is used when every column holds its pair's array; columns that differ are
        written when the same arrays were also given the call before (module docstring), else this
        packet is gathered pair by pair.
        """
        indices = list(indices)
        sizes = [int(n) for n in sizes]
        stride = max(sizes)
        if self._matrix is None or len(indices) != len(self._written) or stride > self._stride:
            self._allocate(len(indices), stride)
        if sizes != self._sizes:
            self._sizes = sizes
            self._slots = [self._x[p * self._stride:p * self._stride + n] for p, n in enumerate(sizes)]
        stale = [p for p, index in enumerate(indices) if self._written[p] is not index]
        stable = len(indices) == len(self._previous) and all(a is b for a, b in zip(indices, self._previous))
        self._previous = indices
        if stale and stable:
            self._write_columns(indices, stale)
            stale = []
        self._pairwise = bool(stale)

    def table_slots(self):
        """
        Return the table vector's part of each pair of the last ``use``: (size_p,) float32 views.

        Tables written there are not copied again by ``__call__`` (pass the views themselves).
        """
        return self._slots

    def _write_columns(self, indices, stale):
        columns = self._matrix.indices.reshape(self.n_cells, len(indices))
        # a block of cells at a time: the stale columns' values as contiguous rows, then copied in
        # transposed (a column written on its own is a strided write through every row, several times
        # slower); the block keeps the transient small
        runs, k = [], 0
        while k < len(stale):
            run = 1                                # stale[k:k + run] are consecutive pairs
            while k + run < len(stale) and stale[k + run] == stale[k] + run:
                run += 1
            runs.append((k, run, stale[k]))
            k += run
        offsets = [np.int32(p * self._stride) for p in stale]
        rows = np.empty((len(stale), _TRANSPOSE_CELLS), dtype=np.int32)
        for a in range(0, self.n_cells, _TRANSPOSE_CELLS):
            b = min(self.n_cells, a + _TRANSPOSE_CELLS)
            for k, p in enumerate(stale):
                np.add(indices[p][a:b], offsets[k], out=rows[k, :b - a], dtype=np.int32)
            for k, run, lo in runs:
                columns[a:b, lo:lo + run] = rows[k:k + run, :b - a].T
        for p in stale:
            self._written[p] = indices[p]
        if self.threads > 1:
            self._blocks = self._row_blocks()

    def _allocate(self, n_pairs, stride):
        n, nnz = self.n_cells, self.n_cells * n_pairs
        # int32 columns: n_pairs * stride stays far below 2**31 (stride <= a few 1e5 entries)
        indptr = np.arange(0, nnz + 1, n_pairs, dtype=np.int32)
        matrix = scipy.sparse.csr_matrix((np.ones(nnz, dtype=np.float32), np.zeros(nnz, dtype=np.int32),
                                          indptr), shape=(n, n_pairs * stride), copy=False)
        matrix.has_sorted_indices = True     # columns increase with the pair within each row
        self._matrix, self._stride = matrix, stride
        self._x = np.zeros(n_pairs * stride, dtype=np.float32)
        self._sizes, self._slots = None, []
        self._written = [None] * n_pairs
        self._blocks = [matrix]
        self.n_rebuilds += 1

    def _row_blocks(self):
        """Cut the matrix into ``threads`` row blocks, built from its current arrays."""
        m = self._matrix
        n_pairs = len(self._written)
        edges = np.linspace(0, self.n_cells, self.threads + 1).astype(int)
        self._edges = edges
        # scipy may copy the arrays it is given, so the blocks are made after every column change
        return [scipy.sparse.csr_matrix((m.data[a * n_pairs:b * n_pairs], m.indices[a * n_pairs:b * n_pairs],
                                         m.indptr[a:b + 1] - m.indptr[a]), shape=(b - a, m.shape[1]))
                for a, b in zip(edges[:-1], edges[1:])]

    def __call__(self, tables, out):
        """
        Write the gather of ``tables`` (float32, one per pair of ``use``) into ``out`` (n_cells,).

        A table that is its pair's ``table_slots`` view is used where it is; any other is copied there.
        """
        if self._pairwise:
            self.last_path = 'pairs'
            return self._pair_by_pair(tables, out)
        self.last_path = 'matrix'
        x, stride = self._x, self._stride
        for p, table in enumerate(tables):
            if table is not self._slots[p]:        # not written in place (``table_slots``)
                x[p * stride:p * stride + table.size] = table
        if len(self._blocks) == 1:
            np.copyto(out, self._matrix @ x)
            return out
        if self._pool is None:
            self._pool = ThreadPoolExecutor(len(self._blocks) - 1, thread_name_prefix='likelihood_gather')
            weakref.finalize(self, self._pool.shutdown, wait=False)
        jobs = [self._pool.submit(block.dot, x) for block in self._blocks[1:]]
        e = self._edges
        np.copyto(out[e[0]:e[1]], self._blocks[0] @ x)
        for k, job in enumerate(jobs, start=1):
            np.copyto(out[e[k]:e[k + 1]], job.result())
        return out

    def _pair_by_pair(self, tables, out):
        """``take`` of each pair's table into ``out``, added pair by pair (the same sums as the matrix)."""
        if self._buf is None:
            # reused between packets: a fresh multi-MB array would page-fault on every packet
            self._buf = np.empty(self.n_cells, dtype=np.float32)
        np.take(tables[0], self._previous[0], out=out)
        for table, index in zip(tables[1:], self._previous[1:]):
            np.take(table, index, out=self._buf)
            np.add(out, self._buf, out=out)
        return out


class CellRowGather:
    """
    ``out[i] = sum_p tables[p][rows[p, i]]`` for a set of cells that grows and shrinks, as one CSR product.

    The coarse-to-fine likelihood's refined cells: their rows (each cell's entry in each pair's stacked
    table) are kept here as the columns of a CSR matrix, ``p * stride + row`` (int32, one row of the
    matrix per cell, its pairs in order), appended, compacted or rewritten per pair as the cells and the
    microphones change, so a packet's gather is one compiled loop (the same float32 sums, in pair order,
    as a ``take`` and an ``add`` per pair).  ``stride`` only grows: the tables' lengths change with the
    levels in use.
    """

    def __init__(self, n_pairs):
        self.n_pairs = int(n_pairs)
        self.stride = 0
        self.size = 0                       # cells held
        self._cols = np.zeros((0, self.n_pairs), dtype=np.int32)
        self._ones = np.ones(0, dtype=np.float32)
        self._indptr = np.zeros(1, dtype=np.int32)
        self._x = np.zeros(0, dtype=np.float32)
        self._sizes, self._slots = None, []
        self._bound = np.zeros(self.n_pairs, dtype=np.intp)

    def nbytes(self):
        """Bytes held by the columns, the ones, the row pointers and the table vector."""
        return int(self._cols.nbytes + self._ones.nbytes + self._indptr.nbytes + self._x.nbytes)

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

    def append(self, rows):
        """Append cells of ``rows`` (n_pairs, k) table entries (after ``widen`` to their tables' lengths)."""
        n, m = self.size, self.size + rows.shape[1]
        if m > self._cols.shape[0]:        # grown by doubling: appending copies nothing as a rule
            cap = max(2 * self._cols.shape[0], m)
            cols = np.empty((cap, self.n_pairs), dtype=np.int32)
            cols[:n] = self._cols[:n]
            self._cols = cols
            self._ones = np.ones(cap * self.n_pairs, dtype=np.float32)
            self._indptr = np.arange(0, (cap + 1) * self.n_pairs, self.n_pairs, dtype=np.int32)
        np.add(rows.T, self._offsets(), out=self._cols[n:m], casting='unsafe')
        if rows.shape[1]:
            np.maximum(self._bound, rows.max(axis=1), out=self._bound)
        self.size = m

    def rewrite(self, pairs, rows):
        """Replace the entries of ``pairs`` (list) of every held cell with ``rows`` (len(pairs), size)."""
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

    def __call__(self, tables):
        """Gather (size,) float32 of the held cells from ``tables`` (one per pair, ``table_slots`` or not)."""
        if not self.size:
            return np.zeros(0, dtype=np.float32)
        for p, table in enumerate(tables):
            if p >= len(self._slots) or table is not self._slots[p]:
                self._x[p * self.stride:p * self.stride + table.size] = table
        m, k = self.size, self.n_pairs
        arrays = (self._ones[:m * k], self._cols[:m].reshape(-1), self._indptr[:m + 1])
        matrix = scipy.sparse.csr_matrix(arrays, shape=(m, k * self.stride), copy=False)
        matrix.has_sorted_indices = True
        return matrix @ self._x
