# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Cell-width levels of pair delay tables: each table max-filtered over widening windows, stacked.

A cell's energy with ``cell_response='max'`` is its pair's largest energy over the delays the cell
spans (``spatial_likelihood``).  For a pair whose level-0 table (the GCC-PHAT energy on its delay
table, ``n`` entries) has level step ``s`` and ``L`` levels, level ``j`` is the table max-filtered over
``+-j * s`` entries (a window clamped to the table, as ``scipy.ndimage``'s ``mode='nearest'``), and the
stack is the ``L`` levels laid end to end, ``(L * n,)``, which the cells' cached indices point into.

How it is computed: one compiled loop over all pairs (``level_loops.c``, built with the package).  Level 1
is a clamped window maximum at three comparisons per entry whatever the window (van Herk / Gil-Werman
block maxima), every further level the maximum of the previous one shifted by ``+-s`` (the two windows
overlap, so they cover the widened one).  Each pair's levels are written straight into the array the
caller gives (the gather's table slot).  Max filters are exact, so the result has the bits of filtering
each table on its own (``test_level_stack`` checks it against ``maximum_filter1d``).  On case (a) of
``bench/bench_core.py`` (6 pairs of 2000-2224 entries, 10-14 levels) the loop replaced about 150 numpy
calls per packet.

Level background (``background=True``): level ``j >= 1`` is shifted by its median over delays minus
level 0's (on a strided sample of about ``BACKGROUND_SAMPLE`` delays: the middle order statistic, as
``numpy.partition`` picks it), so that a wide level keeps only the energy above what its width picks up
from noise (``spatial_likelihood`` explains the span bias).
"""

import numpy as np

from dynarray_ros.acoustics.compiled_loops import level_loops

#: delays sampled per level for its background median: the median of ~128 spread entries is as good a
#: background as all of them, at a fraction of the per-packet cost
BACKGROUND_SAMPLE = 128


class LevelStacker:
    """Stacks the cell-width levels of several pairs' tables (module docstring)."""

    def stack(self, raws, layouts, background, outs=None):
        """
        Return the stacks (one flat (n_levels_p * n_p,) float32 array per pair) of level-0 tables ``raws``.

        ``raws``: list of (n_p,) tables (float32; others are converted); ``layouts``: list of
        (step_p, n_levels_p); ``background``: shift the levels to level 0's median; ``outs``: float32 arrays
        (n_levels_p * n_p,) to write into (None: new arrays; a pair of one level without an ``out`` gets
        its table itself).  Raises ``ValueError`` for a negative step, no level or an empty table.
        """
        raws = [np.ascontiguousarray(raw, dtype=np.float32) for raw in raws]
        outs = list(outs) if outs is not None else [None] * len(raws)
        if not len(raws) == len(layouts) == len(outs):
            raise ValueError(f'{len(raws)} tables, {len(layouts)} layouts and {len(outs)} outs')
        rows = []
        for p, (raw, (_, n_levels)) in enumerate(zip(raws, layouts)):
            if outs[p] is None:
                if n_levels == 1:
                    outs[p] = raw
                    continue
                outs[p] = np.empty(int(n_levels) * raw.size, dtype=np.float32)
            rows.append(p)
        level_loops.stack_levels([raws[p] for p in rows], [int(layouts[p][0]) for p in rows],
                                 [int(layouts[p][1]) for p in rows], bool(background), BACKGROUND_SAMPLE,
                                 [outs[p] for p in rows])
        return outs
