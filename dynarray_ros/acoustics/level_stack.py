# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Cell-width levels of pair delay tables: each table max-filtered over widening windows, stacked.

A cell's energy with ``cell_response='max'`` is its pair's largest energy over the delays the cell
spans (``spatial_likelihood``).  For a pair whose level-0 table (the GCC-PHAT energy on its delay
table, ``n`` entries) has level step ``s`` and ``L`` levels, level ``j`` is the table max-filtered over
``+-j * s`` entries (a window clamped to the table, as ``scipy.ndimage``'s ``mode='nearest'``), and the
stack is the ``L`` levels laid end to end, ``(L * n,)``, which the cells' cached indices point into.

How it is computed: the table is extended by its end values far enough for the widest level (a clamped
window then has the maximum of the extended one), in a scratch array kept between packets; level 1 is a
few whole-array maxima of shifted copies (doubling windows: 2, 4, ... entries; about half the cost of
``maximum_filter1d``'s loop over the window) and every further level one maximum of two copies of the
previous one shifted by ``+-s`` (the two windows overlap, so they cover the widened one).  Each pair's
levels are then written once, shifted by their background, straight into the array the caller gives (the
gather's table vector): no copy of the stack afterwards.  (Stacking the pairs of one step as rows of one
array, one operation per level for all of them, measured slower: the rows leave the cache.)  Max
filters are exact, so the result has the bits of filtering each table on its own.

Level background (``background=True``): level ``j >= 1`` is shifted by its median over delays minus
level 0's (on a strided sample of about ``BACKGROUND_SAMPLE`` delays), so that a wide level keeps only
the energy above what its width picks up from noise (``spatial_likelihood`` explains the span bias).
"""

import numpy as np
from scipy.ndimage import maximum_filter1d

#: delays sampled per level for its background median: the median of ~128 spread entries is as good a
#: background as all of them, at a fraction of the per-packet cost
BACKGROUND_SAMPLE = 128
# scratch arrays kept between packets (one per step and dtype); more than this mean the geometry changed,
# and the old ones are dropped
_MAX_SCRATCH = 16


def _shift_of(levels, n_table):
    """Background shift (n_levels - 1,) of ``levels`` (n_levels, >= n_table) view: median_j - median_0."""
    stride = max(1, n_table // BACKGROUND_SAMPLE)
    sample = levels[:, :n_table:stride]
    mid = sample.shape[1] // 2
    med = np.partition(sample, mid, axis=1)[:, mid]
    return (med[1:] - med[0])[:, None]


class LevelStacker:
    """Stacks the cell-width levels of several pairs' tables (module docstring), reusing its scratch."""

    def __init__(self):
        self._scratch = {}

    def _buffer(self, shape, dtype):
        key = (shape, np.dtype(dtype).str)
        buf = self._scratch.get(key)
        if buf is None:
            if len(self._scratch) >= _MAX_SCRATCH:
                self._scratch.clear()
            buf = self._scratch[key] = np.empty(shape, dtype=dtype)
        return buf

    def stack(self, raws, layouts, background, outs=None):
        """
        Return the stacks (one flat (n_levels_p * n_p,) array per pair) of the level-0 tables ``raws``.

        ``raws``: list of (n_p,) float arrays; ``layouts``: list of (step_p, n_levels_p); ``background``:
        shift the levels to level 0's median; ``outs``: arrays (n_levels_p * n_p,) to write into (None:
        new arrays; a pair of one level without an ``out`` gets its table itself).
        """
        outs = list(outs) if outs is not None else [None] * len(raws)
        groups = {}
        for p, (raw, (step, n_levels)) in enumerate(zip(raws, layouts)):
            n = raw.size
            if outs[p] is None and n_levels > 1:
                outs[p] = np.empty(n_levels * n, dtype=raw.dtype)
            if n_levels == 1:
                if outs[p] is None:
                    outs[p] = raw
                else:
                    outs[p][:] = raw
            elif n < 2 * step:
                self._narrow(raw, step, n_levels, outs[p], background)
            else:
                groups.setdefault((step, raw.dtype.str), []).append(p)
        for (step, _), rows in groups.items():
            self._group(step, [raws[p] for p in rows], [layouts[p][1] for p in rows], [outs[p] for p in rows],
                        background)
        return outs

    @staticmethod
    def _narrow(raw, step, n_levels, out, background):
        """Stack a table shorter than two steps: each level filtered on its own (no extension)."""
        levels = out.reshape(n_levels, raw.size)
        levels[0] = raw
        for j in range(1, n_levels):
            maximum_filter1d(raw, 2 * j * step + 1, output=levels[j], mode='nearest')
        if background:
            levels[1:] -= _shift_of(levels, raw.size)

    def _group(self, step, raws, n_levels, outs, background):
        """Stack the tables of one ``step``, each in the scratch array first, into ``outs``."""
        top = max(n_levels)
        longest = max(r.size for r in raws) + 2 * (top - 1) * step
        flat = self._buffer(((top + 1) * longest,), raws[0].dtype)
        for raw, n_lev, out in zip(raws, n_levels, outs):
            n = raw.size
            pad = (n_lev - 1) * step
            width = n + 2 * pad
            buf = flat[:n_lev * width].reshape(n_lev, width)
            buf[0, :pad] = raw[0]
            buf[0, pad:pad + n] = raw
            buf[0, pad + n:] = raw[-1]
            _centred_max(buf[0], step, buf[1], flat[n_lev * width:(n_lev + 1) * width])
            for j in range(2, n_lev):
                lo = j * step            # level j is exact on [lo, width - lo): level j - 1 shifted by +-step
                np.maximum(buf[j - 1, lo - step:width - lo - step], buf[j - 1, lo + step:width - lo + step],
                           out=buf[j, lo:width - lo])
            levels = out.reshape(n_lev, n)
            levels[0] = raw
            wide = buf[1:, pad:pad + n]
            if background:
                np.subtract(wide, _shift_of(buf[:, pad:pad + n], n), out=levels[1:])
            else:
                levels[1:] = wide


def _centred_max(src, half, row, scratch):
    """
    ``row[i] = max(src[i - half:i + half + 1])`` for ``half <= i < src.size - half``; other entries undefined.

    ``row`` and ``scratch``: arrays as long as ``src``.  By doubling: maxima over 2, 4, ... entries (in
    ``row`` and ``scratch`` in turn, the last in ``scratch``), then one maximum of two overlapping windows
    of the widest: a few whole-array maxima instead of a filter's loop over the window.
    """
    m, window = src.size, 2 * half + 1
    doublings = window.bit_length() - 1
    bufs = (scratch, row) if doublings % 2 else (row, scratch)
    cur, width = src, 1
    for k in range(doublings):
        n = m - 2 * width + 1
        np.maximum(cur[:n], cur[width:width + n], out=bufs[k % 2][:n])
        cur, width = bufs[k % 2], 2 * width
    count = m - window + 1
    np.maximum(cur[:count], cur[window - width:window - width + count], out=row[half:half + count])
