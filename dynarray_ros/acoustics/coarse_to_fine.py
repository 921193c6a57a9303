# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Coarse-to-fine likelihood: every pair on cells twice as wide, full resolution only where it matters.

The per-packet cost of the table likelihood is one lookup per cell and pair, and on a fine grid
(0.05 m cells: 864 000 cells, 28 pairs) those lookups are most of a packet's time and memory.  Most cells
are far from any source and change nothing that is read: extraction keeps the cells near the peak
log-odds, and the sensor model maps a cell by its likelihood alone.  So the likelihood is computed in two
steps:

1. *coarse*: a ``SpatialLikelihood`` on the grid of blocks of 2 x 2 x 2 cells (2 x 2 in a single layer),
   with its own cached lookups (8 times fewer: moved microphones rebuild 8 times smaller lookups).  With
   ``cell_response='max'`` a block scores each pair's largest energy over the delays the block spans, which
   contain the delays of each of its cells: a block's value bounds its cells' from above (to the first
   order of the span, and up to the level background, which brings every level to the same median).
   A block's span is quantised to at most ``coarse_max_levels`` levels (8; the cells' ``max_levels``
   is 16): the blocks only choose the refined ones and bound the others, and half the levels halve
   their stacking per packet.
   A packet of fewer than ``coarse_min_pairs`` pairs is computed at full resolution instead: one pair's
   likelihood is a wide shell (a hyperboloid), not a compact peak, so a fixed share of blocks misses most
   of its high cells, and few pairs cost little at full resolution.  (Measured: robot-only scenes, one
   pair per packet, moved by up to 1 m at 0.1 m cells with blocks; ``bench/coarse_to_fine_accuracy.py``.)
2. *fine*: the blocks whose coarse value is among the packet's highest ``refine_fraction`` and the blocks
   holding a cell at or above ``refine_evidence`` of the peak log-odds are refined: each of their cells
   gets its full-resolution likelihood, its lookups computed directly from the microphone positions
   (``SpatialLikelihood.cell_indices``: the arithmetic of a full lookup, so the same index) and kept for
   the next packet while the block stays refined and its pairs' microphones stay put (as the rows of
   ``likelihood_gather.CellRowGather``: a packet's refined cells are one compiled loop).  A refined
   block stays so while among the highest ``KEEP_FACTOR * refine_fraction`` (the blocks near the threshold
   would otherwise come and go with every packet); the hot blocks of the evidence come from each block's
   largest log-odds, followed through the updates (``BlockPeaks``) rather than read off the grid.

A cell of a block that is not refined takes the block's value.  The measurement (``BlockMeasurement``)
is then a full-resolution likelihood: refined cells exact, the others their block's upper bound.  Its
evidence update (``fuse_blocks``) applies the sensor model of that measurement (its extremes and the
median on the evidence grid's own background cells) to the blocks and to the refined cells.  The
blocks' log-odds are summed per block (``DeferredBlocks``, registered with ``EvidenceGrid.defer``) and
added to their cells in one pass over the grid only when the evidence is read (extraction, persistence,
a team increment): a packet itself touches the blocks and the refined cells, not the 864 000 float64
cells (that pass was most of the update: the grid does not stay in cache between packets).  The result
is that of adding every packet at once up to float64 rounding (the sums are grouped otherwise); with
every block refined the log-odds are those of the full-resolution path, bit for bit
(``test_coarse_to_fine``).

What changes elsewhere: cells far below the peak get their block's (higher) log-odds, so the evidence
outside the refined region is an upper bound; the refined region follows the likelihood and the
evidence, so the cells extraction and refinement read are exact.  Measured on the evaluation scenes
(``bench/coarse_to_fine_accuracy.py``, seeds 0-19 at 0.1 and 0.05 m cells, with the wireless
microphones and the robot pair alone): every one of the 80 estimates is where the full-resolution path
puts it.  The floor-reflection store gets the same pair tables (level 0 does not depend on the cells).

``likelihood_for`` picks the path: coarse to fine when ``coarse_to_fine`` is on, the grid has at least
``coarse_min_cells`` cells (below that the full path costs as little: 5.9 against 6.0 ms CPU per packet
on 108 000 cells and 6 pairs), every axis of more than one cell has an even number of cells and no axis
is a single cell of non-zero extent; else the full-resolution ``SpatialLikelihood``.
"""

import dataclasses
import math
import time

import numpy as np

from dynarray_ros.acoustics.evidence_grid import EvidenceGrid
from dynarray_ros.acoustics.likelihood_gather import CellRowGather
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.core.median import median
from dynarray_ros.core.spatial_grid import GridSpec

#: cells per block along an axis of more than one cell
BLOCK_EDGE = 2
#: a refined block stays refined while its coarse value is among the highest KEEP_FACTOR * refine_fraction:
#: the blocks near the threshold do not come and go with every packet (each new one costs its lookups)
KEEP_FACTOR = 2.0
#: refined blocks no longer wanted are dropped once they are this share of the refined blocks
COMPACT_SHARE = 0.25
# cells sampled to place the refine_fraction threshold: its quantile, not an exact rank, is needed
_THRESHOLD_SAMPLE = 4096


def coarse_grid(grid: GridSpec):
    """
    Return the grid of blocks of ``grid`` and the cells per block along each axis (None: it has none).

    Blocks are ``BLOCK_EDGE`` cells wide along every axis of more than one cell (one along a zero-extent
    axis); ``grid`` needs an even number of cells along those axes.
    """
    factors = []
    for axis, n in enumerate(grid.shape):
        extent = grid.max[axis] - grid.min[axis]
        if n == 1 and extent > 0:
            return None
        factors.append(BLOCK_EDGE if n > 1 else 1)
        if n % factors[-1]:
            return None
    if factors == [1, 1, 1]:
        return None
    return GridSpec(grid.min, grid.max, BLOCK_EDGE * grid.resolution), tuple(factors)


class BlockMeasurement:
    """
    One packet's full-resolution likelihood as blocks plus refined cells.

    Attributes
    ----------
    coarse : ndarray (n_blocks,) float32
        Each block's likelihood (its cells' value where the block is not refined).
    blocks : ndarray (m,) intp
        The refined blocks.
    cells : ndarray (m * c,) intp
        Their cells (``c`` per block, block by block).
    values : ndarray (m * c,) float32
        The cells' full-resolution likelihood.

    """

    def __init__(self, coarse, blocks, cells, values, layout, peaks=None, deferred=None):
        self.coarse, self.blocks, self.cells, self.values = coarse, blocks, cells, values
        self._layout, self._peaks, self._deferred = layout, peaks, deferred
        self._medians = {}
        extremes = [-np.inf, np.inf]
        if blocks.size < coarse.size:
            free = coarse.copy()
            free[blocks] = -np.inf               # blocks whose value no cell takes
            extremes[0] = free.max()
            free[blocks] = np.inf
            extremes[1] = free.min()
        if values.size:
            extremes = [max(extremes[0], float(values.max())), min(extremes[1], float(values.min()))]
        self.max, self.min = float(extremes[0]), float(extremes[1])

    @property
    def n_cells(self):
        """Cells of the full-resolution grid."""
        return self._layout.n_cells

    def at(self, cells):
        """Return the measurement (k,) float32 at flat cell indices ``cells`` (k,) (or a slice)."""
        if isinstance(cells, slice):
            block, child = self._layout.sample_of(cells)
        else:
            block, child = self._layout.block_of(np.asarray(cells))
        out = self.coarse[block]
        slot = self._layout.slots[block]
        refined = slot >= 0
        out[refined] = self.values[slot[refined] * self._layout.children + child[refined]]
        return out

    def median(self, cells):
        """Median of the measurement on ``cells``; a slice's is kept (the update and the stats ask for it)."""
        if not isinstance(cells, slice):
            return median(self.at(cells))
        key = (cells.start, cells.stop, cells.step)
        if key not in self._medians:
            self._medians[key] = median(self.at(cells))
        return self._medians[key]


class _BlockLayout:
    """Which cells form which block: the fine and coarse shapes, and the cache slot of each block."""

    def __init__(self, grid, coarse, factors):
        self.shape, self.coarse_shape, self.factors = grid.shape, coarse.shape, factors
        self.n_cells = grid.n_cells
        self.children = int(np.prod(factors))
        offsets = np.stack(np.meshgrid(*[np.arange(f) for f in factors], indexing='ij'), -1).reshape(-1, 3)
        self._offsets = offsets                  # (children, 3) cell offsets inside a block
        self.slots = np.full(coarse.n_cells, -1, dtype=np.intp)
        self._samples = {}

    def sample_of(self, cells):
        """``block_of`` a slice of flat cell indices (e.g. the evidence grid's background cells), cached."""
        key = (cells.start, cells.stop, cells.step)
        if key not in self._samples:
            self._samples[key] = self.block_of(np.arange(self.n_cells)[cells])
        return self._samples[key]

    def block_of(self, cells):
        """Block (k,) and child number (k,) of flat cell indices ``cells`` (k,)."""
        ijk = np.unravel_index(cells, self.shape)
        f = self.factors
        block = np.ravel_multi_index(tuple(ijk[i] // f[i] for i in range(3)), self.coarse_shape)
        child = ((ijk[0] % f[0]) * f[1] + ijk[1] % f[1]) * f[2] + ijk[2] % f[2]
        return block, child

    def cells_of(self, blocks):
        """Flat cell indices (m * children,) of ``blocks`` (m,), block by block, children in C order."""
        bijk = np.unravel_index(blocks, self.coarse_shape)
        ijk = [(bijk[i][:, None] * self.factors[i] + self._offsets[None, :, i]).ravel() for i in range(3)]
        return np.ravel_multi_index(tuple(ijk), self.shape)

    def add_blocks(self, fine, coarse):
        """Add ``coarse`` (n_blocks,) to every cell of its block in ``fine`` (n_cells,), in place."""
        (bx, by, bz), (fx, fy, fz) = self.coarse_shape, self.factors
        c3 = coarse.reshape(self.coarse_shape)
        # repeated along z first, so the one broadcast add runs along whole contiguous z rows (a strided
        # add per child was 15 times slower)
        rows = np.repeat(c3, fz, axis=2) if fz > 1 else c3
        fine.reshape(bx, fx, by, fy, bz * fz)[...] += rows[:, None, :, None, :]


class DeferredBlocks:
    """
    Log-odds added per block and not yet to its cells: ``EvidenceGrid.defer``'s addition of ``fuse_blocks``.

    A packet's blocks' log-odds are summed here (n_blocks,) float64 and added to the cells of the grid
    (``_BlockLayout.add_blocks``, a pass over every cell) only when the grid is read: a packet then costs
    a pass over the blocks.  A cell's evidence is its stored value plus its block's deferred sum (the same
    sum, grouped otherwise: equal to adding each packet at once up to float64 rounding).
    """

    def __init__(self, layout):
        self.layout = layout
        self.values = np.zeros(int(np.prod(layout.coarse_shape)))
        self.pending = False
        self._owner = None

    def add(self, evidence: EvidenceGrid, increments):
        """Add ``increments`` (n_blocks,) to the deferred sums of ``evidence`` (one grid's at a time)."""
        if self._owner is not evidence:
            if self._owner is not None:
                self._owner.release(self)     # the sums so far are the other grid's
            self._owner = evidence
        evidence.defer(self)
        self.values += increments
        self.pending = True

    def apply(self, log_odds):
        """Add the deferred sums to the cells of ``log_odds`` (n_cells,) in place; nothing stays deferred."""
        if self.pending:
            self.layout.add_blocks(log_odds, self.values)
            self.discard()

    def discard(self):
        """Drop the deferred sums."""
        if self.pending:
            self.values[:] = 0.0
            self.pending = False

    def scale(self, factor):
        """Forget: scale the deferred sums by ``factor``."""
        if self.pending:
            self.values *= factor


class BlockPeaks:
    """
    The largest log-odds of each block's cells, followed through ``fuse_blocks`` without a pass over the grid.

    A block that is not refined adds one value to all its cells, so its maximum moves by that value (and
    scales with forgetting): rounding is monotonic, so the followed maxima are exact.  A refined block's is
    taken from its cells.  When the evidence changed otherwise (its array or update count is not the one
    last followed: a reset, a reload, a full-resolution packet) the maxima are taken from the grid again.
    """

    def __init__(self, layout):
        self.layout = layout
        self.values = None
        self._seen = None

    def of(self, evidence: EvidenceGrid):
        """Return the block maxima (n_blocks,) float64 of ``evidence.log_odds``."""
        if self.values is None or self._seen != (id(evidence.stored_log_odds), evidence.n_updates):
            f, b = self.layout.factors, self.layout.coarse_shape
            lo = evidence.log_odds.reshape(b[0], f[0], b[1], f[1], b[2], f[2])
            self.values = lo.max(axis=(1, 3, 5)).ravel()
            self._seen = (id(evidence.stored_log_odds), evidence.n_updates)
        return self.values

    def follow(self, evidence: EvidenceGrid, before, increments=None, measurement=None, deferred=None,
               stored=None):
        """
        Follow one update of ``evidence`` from the maxima ``before`` it (``of``, changed in place).

        Forgetting, then block ``increments`` (n_blocks,) added, the refined cells of ``measurement`` taken
        (their stored log-odds, ``stored`` if given (read off the grid otherwise), plus their block's sum in
        ``deferred``, a ``DeferredBlocks``, if given).
        """
        if evidence.forgetting > 0.0:
            before *= 1.0 - evidence.forgetting
        if increments is not None:
            before += increments
            m = measurement.blocks.size
            if m:
                if stored is None:
                    stored = evidence.stored_log_odds[measurement.cells]
                cells = stored.reshape(m, -1).max(axis=1)
                if deferred is not None and deferred.pending:
                    cells += deferred.values[measurement.blocks]
                before[measurement.blocks] = cells
        self._seen = (id(evidence.stored_log_odds), evidence.n_updates)


class CoarseToFineLikelihood:
    """
    The spatial likelihood of ``grid`` computed coarse to fine (module docstring).

    Same parameters as ``SpatialLikelihood``; ``grid`` must have blocks (``coarse_grid``).  ``compute``
    returns a ``BlockMeasurement`` (a full-resolution likelihood for a packet of few pairs); the attributes
    the pipeline reads of a ``SpatialLikelihood`` are there too: ``last_pair_tables``, ``last_cross_power``,
    ``last_pair_ids``, ``last_pair_weights``, ``last_dropped_pairs`` of the last packet,
    ``n_lookup_rebuilds`` of both grids, ``settings``, ``band``, ``latencies``, ``ego_notch``,
    ``speed_of_sound``, ``sample_rate``.
    """

    def __init__(self, grid: GridSpec, sample_rate, speed_of_sound=343.0,
                 settings: LikelihoodSettings = LikelihoodSettings(), latencies=None, ego_lags=None):
        made = coarse_grid(grid)
        if made is None:
            raise ValueError(f'{grid} has no blocks of {BLOCK_EDGE} cells (an odd number of cells on an '
                             'axis)')
        self.grid = grid
        self.coarse_grid, factors = made
        # the blocks' levels are capped by coarse_max_levels: coarser steps of a block's span, half the
        # stacking and a smaller table vector per packet (bench/coarse_to_fine_accuracy.py: the same
        # estimates)
        levels = min(settings.max_levels, settings.coarse_max_levels)
        self.coarse = SpatialLikelihood(self.coarse_grid, sample_rate, speed_of_sound,
                                        dataclasses.replace(settings, max_levels=levels), latencies=latencies,
                                        ego_lags=ego_lags)
        self._settings = settings
        # the fine likelihood lays out tables and computes the refined cells' indices; it caches lookups only
        # for packets of fewer than coarse_min_pairs pairs
        self.fine = SpatialLikelihood(grid, sample_rate, speed_of_sound, settings, latencies=latencies)
        # one ego-noise notch for both paths: packets of the robot pair alone go the fine way, larger ones the
        # coarse way, and each pair's mean prominence (and its diagnostic) must see them all
        self.fine.ego_notch = self.coarse.ego_notch
        self.layout = _BlockLayout(grid, self.coarse_grid, factors)
        self.peaks = BlockPeaks(self.layout)
        self.deferred = DeferredBlocks(self.layout)
        self.last_timing = {}
        self._buffer = np.empty(self.coarse_grid.n_cells, dtype=np.float32)
        self._last = self.coarse
        self._clear_refined([])

    def __getattr__(self, name):
        if name in ('last_pair_tables', 'last_cross_power', 'last_pair_ids', 'last_pair_weights',
                    'last_dropped_pairs'):
            return getattr(self._last, name)      # of the last packet (full resolution for few pairs)
        if name == 'n_lookup_rebuilds':
            return self.coarse.n_lookup_rebuilds + self.fine.n_lookup_rebuilds
        if name == 'settings':
            return self.__dict__['_settings']
        if name in ('band', 'latencies', 'speed_of_sound', 'sample_rate', 'tau_resolution', 'ego_notch'):
            return getattr(self.coarse, name)
        raise AttributeError(name)

    def _clear_refined(self, keys):
        self._keys = list(keys)
        self._entries = [None] * len(keys)   # the coarse lookups the rows were computed for
        self._layouts = [None] * len(keys)
        self._used_layouts = [None] * len(keys)
        self._blocks = np.zeros(0, dtype=np.intp)
        self.layout.slots[:] = -1
        self._cell_buf = np.zeros(0, dtype=np.intp)
        self._cells = self._cell_buf
        self._rows = CellRowGather(len(keys))     # the refined cells' table entries, one row per cell

    @property
    def cached_pairs(self):
        """Ids of the pairs whose coarse lookups are cached, least recently used first."""
        return self.coarse.cached_pairs

    def cache_bytes(self):
        """Bytes of the cached lookups (coarse, and full-resolution ones of few-pair packets) and indices."""
        return (self.coarse.cache_bytes() + self.fine.cache_bytes()
                + int(self._rows.nbytes() + self._cell_buf.nbytes))

    def clear_cache(self):
        """Drop every cached lookup and refined index (rebuilt on demand)."""
        self.coarse.clear_cache()
        self.fine.clear_cache()
        self._clear_refined([])

    def select(self, coarse, evidence=None):
        """
        Return the blocks to refine, bool (n_blocks,).

        The highest ``refine_fraction`` of ``coarse`` (n_blocks,) and those holding a cell of ``evidence``
        (``EvidenceGrid``) at or above ``refine_evidence`` of its positive peak log-odds.
        """
        st = self.settings
        wanted = np.zeros(coarse.size, dtype=bool)
        if st.refine_fraction >= 1.0:
            wanted[:] = True
        elif st.refine_fraction > 0:
            sample = np.sort(coarse[::max(1, coarse.size // _THRESHOLD_SAMPLE)])
            rank = min(sample.size - 1, int(sample.size * (1.0 - st.refine_fraction)))
            wanted |= coarse >= sample[rank]
            # hysteresis: a refined block stays so while among the highest KEEP_FACTOR * refine_fraction
            keep = self._blocks[coarse[self._blocks] >= sample[max(0, int(sample.size * (
                1.0 - KEEP_FACTOR * st.refine_fraction)))]]
            wanted[keep] = True
        if evidence is not None and st.refine_evidence < 1.0:
            peaks = self.peaks.of(evidence)
            peak = float(peaks.max())
            if peak > 0:
                wanted |= peaks >= st.refine_evidence * peak
        return wanted

    def _refresh(self, entries, wanted):
        """
        Hold the refined cells' indices for the ``wanted`` blocks (bool (n_blocks,)) and these lookups.

        Blocks no longer wanted stay refined until they are ``COMPACT_SHARE`` of the refined ones (then
        they are dropped at once): dropping copies every row, keeping one costs only its cells' gather.
        """
        keys = self.coarse.last_pair_ids
        if keys != self._keys:
            self._clear_refined(keys)
        keep = wanted[self._blocks]
        compacted = keep.size - np.count_nonzero(keep) > COMPACT_SHARE * keep.size
        if compacted:
            self._store(np.repeat(keep, self.layout.children))
            self._blocks = self._blocks[keep]
        held = self._blocks.size
        stale = [p for p, e in enumerate(entries) if self._entries[p] is not e]
        if stale and self._cells.size:
            moved = [(entries[p].pos_a, entries[p].pos_b) for p in stale]
            layouts, rows = self.fine.cell_indices(moved, self._cells)
            self._rows.widen(max(lay[1] * lay[4] for lay in layouts))
            self._rows.rewrite(stale, rows)
        new = wanted.copy()
        new[self._blocks] = False
        new = np.flatnonzero(new)
        self.last_new_blocks = int(new.size)
        if new.size or stale:
            cells = self.layout.cells_of(new)
            self._layouts, rows = self.fine.cell_indices([(e.pos_a, e.pos_b) for e in entries], cells)
            self._rows.widen(max(lay[1] * lay[4] for lay in self._layouts))
            self._entries = list(entries)
            self._store(None, cells, rows)
            self._blocks = np.concatenate([self._blocks, new])
        if compacted:
            self.layout.slots[:] = -1
            self.layout.slots[self._blocks] = np.arange(self._blocks.size)
        elif new.size:                        # appended: the held blocks keep their slots
            self.layout.slots[new] = np.arange(held, held + new.size)
        if new.size or stale:
            # the levels the refined cells use: only those are stacked per packet (dropped cells can only
            # lower it, so it stays an upper bound until the next change)
            used = self._rows.row_bound() // np.array([lay[1] for lay in self._layouts]) + 1 \
                if self._cells.size else np.ones(len(self._layouts), dtype=int)
            self._used_layouts = [lay[:4] + (int(min(lay[4], u)),) for lay, u in zip(self._layouts, used)]

    def _store(self, kept=None, cells=None, rows=None):
        """Keep the ``kept`` (bool) refined cells, or append ``cells`` (k,) with ``rows`` (n_pairs, k)."""
        n = self._cells.size
        if kept is not None:
            m = int(np.count_nonzero(kept))
            self._cell_buf[:m] = self._cells[kept]
            self._rows.keep(kept)
        else:
            m = n + cells.size
            if m > self._cell_buf.size:      # grown by doubling: appending copies nothing as a rule
                cell_buf = np.empty(max(2 * self._cell_buf.size, m), dtype=np.intp)
                cell_buf[:n] = self._cells
                self._cell_buf = cell_buf
            self._cell_buf[n:m] = cells
            self._rows.append(rows)
        self._cells = self._cell_buf[:m]
        return m

    def compute(self, frames, mic_ids, positions, position_sigmas=None, pairs=None, evidence=None):
        """
        One packet's ``BlockMeasurement``; arguments as ``SpatialLikelihood.compute``.

        ``evidence``: the ``EvidenceGrid`` so far (its high cells are refined; None: by likelihood only).
        A packet of fewer than ``coarse_min_pairs`` pairs gets its full-resolution likelihood (n_cells,)
        float32 instead (``SpatialLikelihood.compute``, with its own cached lookups).
        """
        n = len(mic_ids)
        if (n * (n - 1) // 2 if pairs is None else len(pairs)) < self.settings.coarse_min_pairs:
            out = self.fine.compute(frames, mic_ids, positions, position_sigmas, pairs)
            self.last_timing, self._last = self.fine.last_timing, self.fine
            return out
        self._last = self.coarse
        coarse = self.coarse.compute(frames, mic_ids, positions, position_sigmas, pairs, out=self._buffer)
        t0 = time.perf_counter()
        entries = [e for e, _ in self.coarse.last_pair_tables]
        self._refresh(entries, self.select(coarse, evidence))
        t1 = time.perf_counter()
        slots = self._rows.table_slots([lay[1] * lay[4] for lay in self._used_layouts])
        level0 = [t for _, t in self.coarse.last_pair_tables]
        tables = self.fine.level_tables(level0, self._used_layouts, slots)
        t2 = time.perf_counter()
        # pair by pair in pair order: the float32 sums of the full-resolution gather
        values = self._rows(tables)
        t3 = time.perf_counter()
        timing = dict(self.coarse.last_timing)
        timing['lookup_s'] += t1 - t0
        timing['gcc_s'] += t2 - t1
        timing['gather_s'] += t3 - t2
        self.last_timing = timing
        return BlockMeasurement(coarse, self._blocks, self._cells, values, self.layout, self.peaks,
                                self.deferred)


def fuse_blocks(evidence: EvidenceGrid, measurement: BlockMeasurement):
    """
    Fuse a ``BlockMeasurement`` into ``evidence`` as ``EvidenceGrid.update`` fuses a likelihood.

    The sensor model is the measurement's (its extremes, its median on ``evidence.background_cells``); the
    blocks' log-odds are added to the measurement's ``DeferredBlocks`` (to their cells when the evidence
    is read; at once without one), the refined cells' to those cells.  Returns True when the measurement
    was informative.
    """
    background = measurement.median(evidence.background_cells) if evidence.scaling == 'median' else math.nan
    model = evidence.sensor_model(measurement.max, measurement.min, background)
    peaks = measurement._peaks
    before = None if peaks is None else peaks.of(evidence)
    if not evidence.begin_update(model):
        if peaks is not None:
            peaks.follow(evidence, before)
        return False
    blocks = evidence.log_odds_increment(measurement.coarse, model)
    blocks[measurement.blocks] = 0.0         # the refined cells get their own
    deferred = measurement._deferred
    if deferred is None:
        measurement._layout.add_blocks(evidence.log_odds, blocks)
    else:
        deferred.add(evidence, blocks)
    # the refined cells' new log-odds gathered once: written back, and their blocks' maxima taken from them
    cells = evidence.stored_log_odds[measurement.cells]
    cells += evidence.log_odds_increment(measurement.values, model)
    evidence.stored_log_odds[measurement.cells] = cells
    if peaks is not None:
        peaks.follow(evidence, before, blocks, measurement, deferred, cells)
    return True


def likelihood_for(grid: GridSpec, sample_rate, speed_of_sound=343.0,
                   settings: LikelihoodSettings = LikelihoodSettings(), latencies=None, ego_lags=None):
    """
    Return the coarse-to-fine likelihood of ``grid`` if ``settings`` ask for it and it can, else full.

    ``latencies`` and ``ego_lags``: as ``SpatialLikelihood``'s.
    """
    if (settings.coarse_to_fine and grid.n_cells >= settings.coarse_min_cells
            and coarse_grid(grid) is not None):
        return CoarseToFineLikelihood(grid, sample_rate, speed_of_sound, settings, latencies, ego_lags)
    return SpatialLikelihood(grid, sample_rate, speed_of_sound, settings, latencies=latencies,
                             ego_lags=ego_lags)
