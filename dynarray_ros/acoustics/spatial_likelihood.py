# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Spatial likelihood: the GCC-PHAT energy of every microphone pair mapped onto a grid of cells.

For a cell at ``l`` and a pair (a, b) the predicted time difference of arrival is
``tau(l) = (|l - b| - |l - a|) / c``; the likelihood of the cell is the weighted mean over pairs of
the pair's GCC-PHAT energy at that delay (``gcc_phat``: energies in [-1, 1], so the likelihood is
in [-1, 1] too, whatever the number of pairs).

Speed (the paper's interpolation idea, section III.B.3): ``tau(l)`` depends only on geometry, so
for every pair the index of the nearest entry of a regular delay table over ``[-d/c, d/c]`` is
computed once per cell and cached (uint16, keyed by the pair's microphone ids).  Per packet the
pair's energy is evaluated exactly on that table (chirp-z transform, two FFTs) and the likelihood is
one gather per pair.  The table has ``max(n_delays, table_oversampling * samples spanned + 1)``
entries, so nearest-entry lookup is off by at most ``1 / (2 * table_oversampling)`` samples (0.05
samples by default): at that point nearest and interpolated values coincide to well below the
GCC-PHAT noise (``bench/bench_core.py`` prints the measured difference from the exact per-cell sum).

The gather of all pairs is one compiled loop over the cached indices (``likelihood_gather``): each
cell's pairs in order, the same float32 sums as one ``numpy.take`` per pair.  With ``gather_threads`` > 1
its cells are split between up to that many threads (same result), each getting at least
``likelihood_gather.MIN_THREAD_LOOKUPS`` lookups.  One thread is the default: the nodes share a small
robot computer, and a second thread only helps when a core is idle.

Cells are volumes, not points: the GCC-PHAT peak is about one sample wide (3 cm of path at
11025 Hz) while the delay inside a 0.1 m cell varies by up to 0.5 ms, so sampling only the cell
centre misses the peak for sources off the centre.  With ``cell_response='max'`` (default) a cell
takes the largest energy over the delays its volume spans: to first order the delay in a cell of
edge ``r`` varies by ``+-(r / 2) * ||grad tau||_1`` with ``grad tau = (u_b - u_a) / c`` (``u`` the
unit vectors from the microphones to the cell).  That half width is quantised to a few levels per
pair; each level is the delay table max-filtered over that width, and the cached index points into
the stacked levels, so the per-packet cost stays one gather per pair and cell.  The levels are stacked
by ``level_stack`` straight into the gather's table slots (``LikelihoodGather.table_slots``).  A source
anywhere in a cell then scores every pair's peak in that cell.  ``cell_response='center'`` samples the centre
delay only (the paper's formulation).

Span bias (``level_background=True``, default): the maximum of a noisy correlation over a wide delay
span is larger than over a narrow one, so without a correction cells whose span is wide for every
pair -- those inside the array, between and near the microphones, where ``||grad tau||`` is large --
score every pair "near its peak" although no pair has a peak there.  Measured on 160 random
reverberant scenes (``scenes.random_scene``, seeds 1000-1159): the median of a level's table rose from
0.01-0.04 (level 0) to 0.06-0.08 (levels 4-12) and such cells 0.4-0.7 m from the robot microphones
won three scenes by 4.5-5.3 m.  So each level's table has its own background, the median over its
delays (on a strided sample of ~128 delays), brought to level 0's: a cell scores its pair's energy
above what a span of its width picks up from reverberation and noise alone, and a cell of narrow
span keeps its plain GCC-PHAT energy.  The shift applies only when two or more pairs are summed: the
ghosts come from adding pair maxima taken at different points of a cell, while a single pair's maximum
over a cell is exact (and its own peak, spread over a wide level, would inflate that level's median:
with one pair per packet -- the paper's two-wireless-microphone experiment, ``evaluation.hand_trials`` --
shifting raises the 4-position mean error from 0.04 to 0.47 m).

A microphone that moves more than ``move_tolerance`` metres from where a pair's lookup was built
invalidates the lookups of the pairs it belongs to, and only those.

Pair weights (optional): a microphone position error ``sigma`` (m) shifts the predicted delay by up
to ``sigma / c``; for a pair the delay error is ``sigma_tau = sqrt(sa^2 + sb^2) / c``.  With a full
position covariance ``C`` (m^2) per microphone the error depends on the direction: toward a cell along
the unit vector ``u`` from the microphone it is ``sigma_tau^2 = (u_a^T C_a u_a + u_b^T C_b u_b) / c^2``.
A pair has one weight for all cells, so the per-cell variance is averaged over the cells: ``u^T C u``
averaged over a coarse subsample of the grid's cells (the centre cell of each of at most
``DIRECTION_SAMPLES_PER_AXIS`` equal blocks per axis) is ``trace(C M)`` with ``M`` the mean of ``u u^T``
over those cells, computed per microphone per packet (``delay_variances``).  With ``C = sigma^2 I`` that is
``sigma^2`` (``trace(M) = 1``), taken as such, so an isotropic microphone weighs exactly the same either
way.  This is
compared with the half width of the GCC-PHAT main lobe, ``tau_res = 1 / (2 f_high)`` (``f_high`` the
upper band edge, Nyquist by default): ``w = 1 / (1 + (sigma_tau / tau_res)^2)``.  A pair whose delay
error is small against its resolution keeps weight ~1, one whose error spans the main lobe gets
~1/2, and one with a much larger error contributes little.  User weights ``pair_weights`` (a
mapping ``(id_a, id_b) -> factor``) multiply these.

Channel latencies (optional, ``latencies``: microphone id -> s): a channel its hardware delays is
advanced by its latency in the frequency domain before the cross-spectra (``gcc_phat.advance_spectra``),
so every pair table -- the likelihood's and ``last_pair_tables``, which the floor-reflection store
evaluates -- holds the corrected delays.

Ego-noise notch (optional, ``ego_lags``: the known delays of the robot's own noise on pairs of robot
microphones, ``ego_noise``): in a packet whose pairs are all such pairs, each pair's level-0 table is
set to its median within ``ego_notch`` samples of those delays before the levels are stacked, so the
likelihood, ``last_pair_tables`` and the floor-reflection store all see the notched table; a pair is
notched only while its ego-noise is heard when ``ego_audible`` > 0 (the mean prominence of those delays
in its tables over ``ego_audible_packets`` packets; off by default).
"""

from collections import OrderedDict
from dataclasses import dataclass
import time
from typing import ClassVar, Optional, Tuple

import numpy as np

from dynarray_ros.acoustics.ego_noise import DEFAULT_MEMORY, EgoNoiseNotch
from dynarray_ros.acoustics.gcc_phat import (advance_spectra, band_bins, bin_omegas, channel_spectra,
                                             cross_power_spectra, DEFAULT_EPS, DEFAULT_N_DELAYS,
                                             DelayTablePlan, direct_energy, phat_cross_spectra, PlanBatch)
from dynarray_ros.acoustics.level_stack import LevelStacker
from dynarray_ros.acoustics.likelihood_gather import LikelihoodGather
from dynarray_ros.acoustics.stream_inclusion import DEFAULT_MIN_SEPARATION, microphone_pairs
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import check_settings, tunable

# uint16 indices address tables up to this length
_UINT16_ENTRIES = 65535
# cells per slab of x planes in a lookup build: the slab's float32 temporaries stay in cache (128 kB each)
_SLAB_CELLS = 32768
# distances below this (m) are clamped when forming unit vectors (a microphone at a cell centre)
_MIN_UNIT_DISTANCE = 1e-6
#: blocks per axis of the subsample over which a covariance's delay variance is averaged: on the default
#: 60 x 60 x 30 grid the 1728 cells give it within 0.4-0.8 % of the all-cell mean (random microphones and
#: covariances, worst of 300; 2.3 % on a 120 x 120 layer), at 0.3-0.7 ms per microphone
DIRECTION_SAMPLES_PER_AXIS = 12
WINDOWS = ('hann', 'hamming', 'blackman', 'boxcar')


@dataclass(frozen=True)
class LikelihoodSettings:
    """Tunables of the GCC-PHAT spatial likelihood (array file section ``tuning.likelihood``)."""

    SECTION: ClassVar[str] = 'likelihood'
    n_delays: int = tunable(DEFAULT_N_DELAYS, 'minimum delay-table length per pair (the paper: 2000)',
                            'entries', lo=2, hi=_UINT16_ENTRIES)
    band_low_hz: float = tunable(0.0, 'lower edge of the GCC-PHAT band (0: from the first bin above DC)',
                                 'Hz', lo=0, hi=1e6)
    band_high_hz: float = tunable(0.0, 'upper edge of the GCC-PHAT band (0: up to Nyquist)', 'Hz',
                                  lo=0, hi=1e6)
    window: str = tunable('hann', 'analysis window of each packet', choices=WINDOWS)
    phat_beta: float = tunable(1.0, 'PHAT exponent (1: PHAT, the paper; lower keeps some magnitude '
                                    'weighting)', lo=0, hi=1)
    eps: float = tunable(DEFAULT_EPS, 'relative magnitude floor of the PHAT weight', lo=0, hi=1)
    table_oversampling: float = tunable(10.0, 'minimum table entries per sample period of delay', 'entries',
                                        lo=0.1, hi=1000)
    cell_response: str = tunable('max', "a cell's energy: the maximum over the delays its volume spans, "
                                        'or the centre delay\'s', choices=('max', 'center'))
    max_levels: int = tunable(16, "cap on the quantised cell-width levels per pair (cell_response 'max')",
                              lo=1, hi=1024)
    level_background: bool = tunable(True, "shift each cell-width level to the plain energy's median "
                                           '(removes the span bias of the maximum)')
    move_tolerance: float = tunable(0.005, "microphone motion before its pairs' lookups are rebuilt", 'm',
                                    lo=0, hi=1)
    min_separation: float = tunable(DEFAULT_MIN_SEPARATION, 'pairs closer than this are dropped as '
                                                            'degenerate', 'm', lo=0, hi=1)
    max_cached_pairs: int = tunable(64, 'least recently used pair lookups beyond this many are freed',
                                    'pairs', lo=1, hi=100000)
    gather_threads: int = tunable(1, 'threads gathering the likelihood at most, each over its own range of '
                                     'cells of at least a million lookups (same result; more only help with '
                                     'idle cores)', 'threads', lo=1, hi=64)
    coarse_to_fine: bool = tunable(True, 'likelihood on blocks of 2 x 2 x 2 cells, full resolution only in '
                                         'the refined blocks (acoustics.coarse_to_fine); off: every cell at '
                                         'full resolution')
    coarse_min_cells: int = tunable(200000, 'grids of fewer cells are computed at full resolution whatever '
                                            'coarse_to_fine says', 'cells', lo=0, hi=10 ** 12)
    coarse_min_pairs: int = tunable(3, 'packets of fewer microphone pairs are computed at full resolution '
                                       '(their likelihood is a wide shell, not a compact peak, and few pairs '
                                       'are cheap at full resolution)', 'pairs', lo=1, hi=100000)
    refine_fraction: float = tunable(0.03, "fraction of the blocks, those of a packet's highest coarse "
                                           'likelihood, refined to full resolution', lo=0, hi=1)
    refine_evidence: float = tunable(0.5, 'blocks holding a cell at or above this fraction of the peak '
                                          'log-odds are refined too (1: none for the evidence)', lo=0, hi=1)
    ego_notch: float = tunable(1.25, 'half width of the notch at each known ego-noise delay of a pair of '
                                     'robot microphones (acoustics.ego_noise; applies when the array file '
                                     'lists ego_noise sources; 0: off)', 'samples', lo=0, hi=64)
    ego_notch_mixed: bool = tunable(False, 'notch the robot pairs also in packets with other pairs (a '
                                           'wireless microphone); off: only when the robot pairs are alone')
    ego_audible: float = tunable(0.0, "a robot pair is notched while its table's mean prominence at the "
                                      'ego-noise delays is at least this (acoustics.ego_noise: the fan is '
                                      'heard; 0: in every packet of robot pairs alone)', lo=0, hi=1)
    ego_audible_packets: float = tunable(DEFAULT_MEMORY, 'packets over which that prominence is averaged '
                                                         '(a plain mean of the first ones, then exponential)',
                                         'packets', lo=1, hi=1e6)
    coarse_max_levels: int = tunable(8, "cap on the cell-width levels per pair of the coarse-to-fine path's "
                                        'blocks (their values only choose the refined blocks and bound the '
                                        'others; max_levels still caps it)', lo=1, hi=1024)

    def __post_init__(self):
        """Check every field against its declaration, then the relation between the band's edges."""
        check_settings(self)
        if self.band_high_hz > 0 and not self.band_high_hz > self.band_low_hz:
            raise ValueError(f'band_high_hz {self.band_high_hz:g} must be above band_low_hz '
                             f'{self.band_low_hz:g} (or 0 for Nyquist)')

    def band(self, sample_rate) -> Optional[Tuple[float, float]]:
        """Return the GCC-PHAT band as (low, high) Hz at ``sample_rate`` Hz (None: every bin above DC)."""
        if self.band_low_hz == 0.0 and self.band_high_hz == 0.0:
            return None
        high = self.band_high_hz if self.band_high_hz > 0 else float(sample_rate) / 2.0
        return (float(self.band_low_hz), float(high))


class _PairLookup:
    """Cached geometry of one pair: the positions it was built for, its table, cell indices, levels used."""

    __slots__ = ('pos_a', 'pos_b', 'max_delay', 'n_table', 'index', 'level_step', 'n_levels', 'plan',
                 'plan_key')

    def __init__(self, pos_a, pos_b, max_delay, n_table, index, level_step, n_levels):
        self.pos_a = pos_a
        self.pos_b = pos_b
        self.max_delay = max_delay
        self.n_table = n_table
        self.index = index
        self.level_step = level_step
        self.n_levels = n_levels
        self.plan = None
        self.plan_key = None


class SpatialLikelihood:
    """
    GCC-PHAT spatial likelihood over a ``GridSpec``, with cached per-pair cell -> delay lookups.

    Parameters
    ----------
    grid : GridSpec
        World-fixed cells.
    sample_rate : float
        Hz.
    speed_of_sound : float
        m/s.
    settings : LikelihoodSettings
        Band, delay table, window, PHAT exponent, cell response, lookup cache (see its fields).
    pair_weights : mapping or None
        ``{(id_a, id_b): factor}`` multiplying the pair's weight (either id order).
    latencies : mapping or None
        ``{id: s}``: the fixed delay (>= 0 s) of a microphone's channel, removed before GCC-PHAT
        (module docstring); microphones not listed have none.
    ego_lags : mapping or None
        ``{(id_a, id_b): delays s}`` of the robot's ego-noise on pairs of robot microphones
        (``ego_noise.EgoNoise.lags``): with ``settings.ego_notch`` > 0 those delays are notched out of the
        pairs' tables (``ego_noise.EgoNoiseNotch``) in the packets whose pairs are all such pairs (or in
        every packet, ``ego_notch_mixed``); ``compute_direct``, the reference sum, is not notched.

    """

    def __init__(self, grid: GridSpec, sample_rate, speed_of_sound=343.0,
                 settings: LikelihoodSettings = LikelihoodSettings(), pair_weights=None, latencies=None,
                 ego_lags=None):
        if not isinstance(grid, GridSpec):
            raise TypeError(f'grid must be a GridSpec, got {type(grid).__name__}')
        if not isinstance(settings, LikelihoodSettings):
            raise TypeError(f'settings must be LikelihoodSettings, got {type(settings).__name__}')
        self.grid = grid
        self.settings = settings
        self.sample_rate = float(sample_rate)
        if not np.isfinite(self.sample_rate) or self.sample_rate <= 0:
            raise ValueError(f'sample_rate must be positive, got {sample_rate}')
        self.speed_of_sound = float(speed_of_sound)
        if not np.isfinite(self.speed_of_sound) or self.speed_of_sound <= 0:
            raise ValueError(f'speed_of_sound must be positive, got {speed_of_sound}')
        self.band = settings.band(self.sample_rate)
        self.pair_weights = {}
        for (ia, ib), w in dict(pair_weights or {}).items():
            if not (np.isfinite(w) and w >= 0):
                raise ValueError(f'pair weight of ({ia}, {ib}) must be finite and >= 0, got {w}')
            self.pair_weights[tuple(sorted((ia, ib)))] = float(w)
        self.latencies = {}
        for mic_id, d in dict(latencies or {}).items():
            if not (np.isfinite(d) and d >= 0):
                raise ValueError(f'latency of {mic_id!r} must be finite and >= 0 s, got {d}')
            if d > 0:
                self.latencies[str(mic_id)] = float(d)
        f_high = self.sample_rate / 2 if self.band is None else min(self.band[1], self.sample_rate / 2)
        self.tau_resolution = 1.0 / (2.0 * f_high)
        self.ego_notch = (EgoNoiseNotch(ego_lags, settings.ego_notch / self.sample_rate, settings.ego_audible,
                                        settings.ego_audible_packets)
                          if ego_lags and settings.ego_notch > 0 else None)
        self._ego_rows = []
        self.n_lookup_rebuilds = 0
        self.last_dropped_pairs = []
        self.last_pair_ids = []
        self.last_pair_weights = np.zeros(0)
        self.last_timing = {}
        self.last_pair_tables = []
        self._last_spectra = None     # the last packet's channel spectra, pairs, bins, n_fft
        self._lookups = OrderedDict()
        self._bins_cache = {}
        self._gather = LikelihoodGather(grid.n_cells, settings.gather_threads)
        self._stacker = LevelStacker()
        self._plans = None            # the PlanBatch of the last packet's pairs
        self._last_request = (None, [], None)   # keys, lookups and their positions of the last packet

    # geometry ------------------------------------------------------------------------------------------

    def _table_length(self, max_delay):
        span_samples = 2.0 * max_delay * self.sample_rate
        return max(self.settings.n_delays, int(np.ceil(span_samples * self.settings.table_oversampling)) + 1)

    def _pair_layout(self, pos_a, pos_b):
        """Return a pair's table layout: (max_delay s, n_table, scale entries/s, level step, n_levels)."""
        c = self.speed_of_sound
        max_delay = float(np.linalg.norm(pos_b - pos_a)) / c
        n_table = self._table_length(max_delay)
        g = self.grid
        scale = (n_table - 1) / (2.0 * max_delay)        # table entries per second of delay
        if self.settings.cell_response == 'max':
            # ||grad tau||_1 <= 2 sqrt(k) / c for k cell axes
            h_max = 0.5 * g.resolution * 2.0 * np.sqrt(len(self._cell_axes())) / c * scale
            cap = max(1, min(self.settings.max_levels, _UINT16_ENTRIES // n_table))
            step = max(1, int(np.ceil(h_max / max(cap - 1, 1))))
            n_levels = min(cap, int(np.ceil(h_max / step)) + 1)
        else:
            step, n_levels = 1, 1
        return max_delay, n_table, scale, step, n_levels

    def _cell_axes(self):
        g = self.grid
        return [i for i in range(3) if g.shape[i] > 1 or g.max[i] > g.min[i]]

    def _direction_cells(self):
        """Cell centres (k, 3) m over which a covariance's delay variance is averaged (cached)."""
        if getattr(self, '_direction_sample', None) is None:
            axes = []
            for i in range(3):
                a = self.grid.axis_centers(i)
                k = min(DIRECTION_SAMPLES_PER_AXIS, len(a))
                axes.append(a[np.arange(k) * len(a) // k + len(a) // k // 2])  # each block's centre cell
            self._direction_sample = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
        return self._direction_sample

    def _build_lookups(self, requests):
        """
        Build the lookups of several pairs in one pass over the grid.

        ``requests``: list of (pos_a, pos_b), each (3,) m.  Returns one `_PairLookup` per request, whose
        ``index`` (n_cells,) points every cell into the pair's stacked (level, delay) table.

        A microphone usually belongs to several pairs (all of a moving robot microphone's pairs are
        rebuilt together), so its distances and unit vectors to the cells are computed once per slab of
        x planes and shared by its pairs; the slabs keep those temporaries small and in cache.
        """
        g = self.grid
        nx, ny, nz = g.shape
        layouts, rel = self._pair_slots(requests)
        indices = []
        for (max_delay, n_table, scale, step, n_levels), _ in layouts:
            dtype = np.uint16 if n_levels * n_table <= _UINT16_ENTRIES else np.uint32
            indices.append(np.empty(g.n_cells, dtype=dtype))
        planes = max(1, _SLAB_CELLS // (ny * nz))
        scratch = None
        for x0 in range(0, nx, planes):
            x1 = min(nx, x0 + planes)
            dist, unit = self._slab_geometry(rel, x0, x1)
            shape = (x1 - x0, ny, nz)
            if scratch is None or scratch[0].shape != shape:
                scratch = tuple(np.empty(shape, dtype=np.float32) for _ in range(3))
            for p, (layout, (sa, sb)) in enumerate(layouts):
                entry = self._slab_entries(layout, dist[sa], dist[sb], unit.get(sa), unit.get(sb), scratch)
                indices[p][x0 * ny * nz:x1 * ny * nz] = entry.ravel()
        self.n_lookup_rebuilds += len(requests)
        for index in indices:
            # never changed in place: the gather checks an index array's entries once, when it first sees it
            index.setflags(write=False)
        # only the levels some cell points into are stacked per packet: the layout's count comes from a bound
        # on every cell's span, which the grid's cells need not reach (measured: 10-14 % of the entries)
        return [_PairLookup(np.array(pos_a, dtype=float), np.array(pos_b, dtype=float), layout[0], layout[1],
                            index, layout[3], min(layout[4], int(index.max()) // layout[1] + 1))
                for (pos_a, pos_b), (layout, _), index in zip(requests, layouts, indices)]

    def _pair_slots(self, requests):
        """
        Layouts of the requested pairs and the grid-relative coordinates of their distinct microphones.

        Returns ``(layouts, rel)``: ``layouts`` one ``(layout, (slot_a, slot_b))`` per request; ``rel`` slot
        -> (per-axis offsets of the cell centres from the microphone (float32, m), squared y-z distances,
        whether unit vectors are needed: some pair of the microphone spans several levels).
        """
        centers = [self.grid.axis_centers(i) for i in range(3)]
        mics = {}        # position bytes -> (slot, position, needs unit vectors)
        layouts = []
        for pos_a, pos_b in requests:
            layout = self._pair_layout(pos_a, pos_b)
            spans = layout[4] > 1
            slots = []
            for pos in (pos_a, pos_b):
                key = np.asarray(pos, dtype=float).tobytes()
                slot, _, needs = mics.get(key, (len(mics), pos, False))
                mics[key] = (slot, pos, needs or spans)
                slots.append(slot)
            layouts.append((layout, slots))
        # float32 is ample: 1e-7 relative of <= 20 m is 2 um of path, far below a table step
        rel = {}
        for slot, pos, needs in mics.values():
            r = [(centers[i] - pos[i]).astype(np.float32) for i in range(3)]
            rel[slot] = (r, r[1][:, None] ** 2 + r[2][None, :] ** 2, needs)
        return layouts, rel

    def _slab_geometry(self, rel, x0, x1):
        """Distances (slab shape, float32) and unit-vector components of each microphone slot's cells."""
        f32 = np.float32
        axes = self._cell_axes()
        shapes = {0: (slice(x0, x1), None, None), 1: (None, slice(None), None), 2: (None, None, slice(None))}
        dist, unit = {}, {}
        for slot, (r, yz, needs) in rel.items():
            d = np.sqrt(r[0][x0:x1, None, None] ** 2 + yz[None])
            dist[slot] = d
            if needs:
                inv = np.reciprocal(np.maximum(d, f32(_MIN_UNIT_DISTANCE)))
                # u_i: component i of the unit vector from the microphone to the cell
                unit[slot] = [r[i][shapes[i]] * inv for i in axes]
        return dist, unit

    def _slab_entries(self, layout, dist_a, dist_b, unit_a, unit_b, scratch):
        """Return a pair's stacked-table index of every cell of a slab (float32 in ``scratch[0]``)."""
        f32 = np.float32
        c = self.speed_of_sound
        max_delay, n_table, scale, step, n_levels = layout
        entry, l1, t = scratch
        # table entry = (tau + max_delay) * scale with tau = (db - da) / c
        np.subtract(dist_b, dist_a, out=entry)
        entry *= f32(scale / c)
        entry += f32(max_delay * scale)
        np.rint(entry, out=entry)
        np.clip(entry, 0, n_table - 1, out=entry)
        if n_levels > 1:  # then the grid has at least one cell axis
            # ||grad tau||_1 * c = sum_i |u_b,i - u_a,i|
            np.abs(np.subtract(unit_b[0], unit_a[0], out=l1), out=l1)
            for i in range(1, len(unit_a)):
                l1 += np.abs(np.subtract(unit_b[i], unit_a[i], out=t), out=t)
            l1 *= f32(0.5 * self.grid.resolution * scale / c / step)
            np.rint(l1, out=l1)
            np.clip(l1, 0, n_levels - 1, out=l1)
            l1 *= f32(n_table)
            entry += l1
        return entry

    def cell_indices(self, requests, cells):
        """
        Stacked-table index of each of ``cells`` for every pair of ``requests``, computed directly.

        ``requests``: list of (pos_a, pos_b), each (3,) m; ``cells`` (k,) flat indices of this grid.  Returns
        ``(layouts, indices)``: each pair's table layout (as ``pair_layout``) and (n_requests, k) intp
        indices.  The arithmetic is that of a cached lookup (``_build_lookups``), so an index equals the
        cell's entry in a lookup built at the same positions, without building one for the whole grid.
        """
        f32 = np.float32
        layouts, rel = self._pair_slots(requests)
        per_axis = np.unravel_index(np.asarray(cells, dtype=np.intp), self.grid.shape)
        axes = self._cell_axes()
        dist, unit = {}, {}
        for slot, (r, yz, needs) in rel.items():
            d = np.sqrt(r[0][per_axis[0]] ** 2 + yz[per_axis[1], per_axis[2]])
            dist[slot] = d
            if needs:
                inv = np.reciprocal(np.maximum(d, f32(_MIN_UNIT_DISTANCE)))
                unit[slot] = [r[i][per_axis[i]] * inv for i in axes]
        scratch = tuple(np.empty(per_axis[0].shape, dtype=np.float32) for _ in range(3))
        out = np.empty((len(requests), per_axis[0].size), dtype=np.intp)
        for p, (layout, (sa, sb)) in enumerate(layouts):
            out[p] = self._slab_entries(layout, dist[sa], dist[sb], unit.get(sa), unit.get(sb), scratch)
        return [layout for layout, _ in layouts], out

    def level_tables(self, level0, layouts, outs=None):
        """
        Stacked (level, delay) tables of pairs from their weighted level-0 tables, for this grid's cells.

        ``level0``: list of (n_table_p,) float32 weighted GCC-PHAT tables (``last_pair_tables`` of any grid:
        level 0 does not depend on the cells); ``layouts``: the pairs' layouts on this grid
        (``cell_indices``); ``outs``: arrays (n_levels_p * n_table_p,) to write into, or None.  Returns the
        tables ``pair_energies`` would give on this grid (the same bits).
        """
        background = self.settings.level_background and len(level0) > 1
        return self._stacker.stack(level0, [(lay[3], lay[4]) for lay in layouts], background, outs)

    def _stale(self, key, pos_a, pos_b):
        entry = self._lookups.get(key)
        tol = self.settings.move_tolerance
        return (entry is None or np.linalg.norm(entry.pos_a - pos_a) > tol
                or np.linalg.norm(entry.pos_b - pos_b) > tol)

    def _lookups_for(self, keys, pos_pairs):
        """Return the lookups of ``keys`` (id pairs) at ``pos_pairs`` (m), rebuilding the stale ones."""
        requested = np.array(pos_pairs, dtype=float).reshape(len(keys), 6)
        last_keys, last_entries, last_pos = self._last_request
        if last_keys == keys and all(self._lookups.get(k) is e for k, e in zip(keys, last_entries)):
            # a pair whose microphones are exactly where its lookup was built for is not stale (the usual
            # case: static microphones), so only the others are measured
            moved = np.flatnonzero((requested != last_pos).any(axis=1)).tolist()
        else:
            moved = range(len(keys))
        stale = [p for p in moved if self._stale(keys[p], *pos_pairs[p])]
        if stale:
            for p, entry in zip(stale, self._build_lookups([pos_pairs[p] for p in stale])):
                self._lookups[keys[p]] = entry
        for k in keys:
            self._lookups.move_to_end(k)
        entries = [self._lookups[k] for k in keys]
        if stale or last_keys != keys or any(a is not b for a, b in zip(entries, last_entries)):
            built = np.array([np.concatenate([e.pos_a, e.pos_b]) for e in entries]).reshape(-1, 6)
            self._last_request = (list(keys), entries, built)
        return entries

    def _evict(self, keep):
        while len(self._lookups) > max(self.settings.max_cached_pairs, keep):
            self._lookups.popitem(last=False)

    def clear_cache(self):
        """Drop every cached pair lookup (they are rebuilt on demand)."""
        self._lookups.clear()

    @property
    def cached_pairs(self):
        """Ids ``(id_a, id_b)`` of the pairs whose lookups are cached, least recently used first."""
        return list(self._lookups.keys())

    @property
    def gather_threads_used(self):
        """Threads the last packet's gather ran on (``likelihood_gather.MIN_THREAD_LOOKUPS`` per range)."""
        return self._gather.last_threads

    def cache_bytes(self):
        """Bytes held by the cached lookups and the gather's table slots."""
        return int(sum(e.index.nbytes for e in self._lookups.values())) + self._gather.nbytes()

    # per-packet ----------------------------------------------------------------------------------------

    def _bins(self, n_fft):
        bins = self._bins_cache.get(n_fft)
        if bins is None:
            bins = band_bins(n_fft, self.sample_rate, self.band)
            self._bins_cache[n_fft] = bins
        return bins

    def row_latencies(self, mic_ids):
        """Latencies (n_mics,) s of the rows ``mic_ids``, or None when none of them has one."""
        if not self.latencies:
            return None
        out = np.array([self.latencies.get(str(m), 0.0) for m in mic_ids])
        return out if out.any() else None

    def _cross_spectra(self, frames, oriented, bins, latencies=None):
        """
        PHAT cross-spectra (n_pairs, n_used) of ``oriented`` pairs, rows advanced by ``latencies``.

        The channel spectra are kept for ``last_cross_power``.
        """
        st = self.settings
        n = frames.shape[1]
        spectra = channel_spectra(frames, st.window)
        if latencies is not None:
            spectra = advance_spectra(spectra, latencies, n, self.sample_rate)
        self._last_spectra = (spectra, oriented, bins, n)
        return phat_cross_spectra(spectra, oriented, bins, st.eps, n % 2 == 1, st.phat_beta)

    @property
    def last_cross_power(self):
        """
        The last packet's un-whitened cross-power: ``(bins (n_used,) int, n_fft, power (n_pairs, n_used))``.

        The level PHAT takes out, for ``acoustics.source_level`` (``gcc_phat.cross_power_spectra`` of the
        pairs of ``last_pair_tables``, in their order); computed when read, so a pipeline without a level
        store does not pay for it.
        """
        if self._last_spectra is None:
            return np.zeros(0, dtype=np.intp), 0, np.zeros((0, 0), dtype=np.complex64)
        spectra, oriented, bins, n = self._last_spectra
        return bins, n, cross_power_spectra(spectra, oriented, bins, n, self.settings.window)

    def _prepare(self, frames, mic_ids, positions, position_sigmas, pairs):
        frames = np.asarray(frames, dtype=float)
        if frames.ndim != 2:
            raise ValueError(f'frames must have shape (n_mics, n_samples), got {frames.shape}')
        mic_ids = [str(m) for m in mic_ids]
        n = frames.shape[0]
        if len(mic_ids) != n or len(set(mic_ids)) != n:
            raise ValueError(f'need {n} unique microphone ids, got {mic_ids}')
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (n, 3) or not np.all(np.isfinite(positions)):
            raise ValueError(f'positions must be finite with shape ({n}, 3), got shape {positions.shape}')
        variances = delay_variances(positions, position_sigmas, self._direction_cells())
        if pairs is None:
            pairs, dropped = microphone_pairs(mic_ids, positions, self.settings.min_separation)
        else:
            pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
            dropped = []
        self.last_dropped_pairs = dropped
        if pairs.shape[0] == 0:
            raise ValueError(f'no usable microphone pair among {mic_ids} (degenerate pairs: {dropped})')
        # orient every pair by id so the cache key and the delay sign do not depend on channel order
        oriented = np.array([(a, b) if mic_ids[a] < mic_ids[b] else (b, a) for a, b in pairs], dtype=np.intp)
        keys = [(mic_ids[a], mic_ids[b]) for a, b in oriented]
        sig_tau = np.sqrt(variances[oriented[:, 0]] + variances[oriented[:, 1]]) / self.speed_of_sound
        weights = 1.0 / (1.0 + (sig_tau / self.tau_resolution) ** 2)
        weights *= np.array([self.pair_weights.get(k, 1.0) for k in keys])
        if not weights.sum() > 0:
            raise ValueError('all pair weights are zero')
        entries = self._lookups_for(keys, [(positions[a], positions[b]) for a, b in oriented])
        self._evict(len(entries))
        self.last_pair_ids = keys
        self.last_pair_weights = weights
        self._ego_rows = [] if self.ego_notch is None else self.ego_notch.rows(keys)
        if len(self._ego_rows) < len(keys) and not self.settings.ego_notch_mixed:
            self._ego_rows = []      # other pairs outvote the ego-noise's delay (acoustics.ego_noise)
        return frames, oriented, keys, weights / weights.sum(), entries

    def pair_energies(self, frames, oriented, entries, weights=None, latencies=None, outs=None):
        """
        GCC-PHAT energy tables of each pair on its cached delay table.

        ``frames`` (n_mics, n_samples); ``oriented`` (n_pairs, 2) int; ``latencies`` (n_mics,) s or None,
        removed from the rows before the cross-spectra (``row_latencies``); returns a list of
        (n_levels_p * n_table_p,) float64 arrays: level ``j`` is the table max-filtered over
        ``+-j * level_step`` entries (level 0 is the energy itself, with the known ego-noise delays of
        the last ``_prepare``'s robot pairs notched), shifted to level 0's median with
        ``level_background``.  With ``weights`` (n_pairs,) the
        tables are scaled by them and returned as float32.  ``outs``: arrays (n_levels_p * n_table_p,) to
        write the tables into (the gather's table slots), or None.  The level-0 tables are kept in
        ``_level0`` (own arrays, not views of ``outs``).
        """
        n_fft = frames.shape[1]
        bins = self._bins(n_fft)
        cross = self._cross_spectra(frames, oriented, bins, latencies)
        for entry in entries:
            key = (n_fft, entry.max_delay, entry.n_table)
            if entry.plan_key != key:
                dt = 2.0 * entry.max_delay / (entry.n_table - 1)
                entry.plan = DelayTablePlan(bins, n_fft, self.sample_rate, -entry.max_delay, dt,
                                            entry.n_table)
                entry.plan_key = key
        plans = [e.plan for e in entries]
        if self._plans is None or not self._plans.same_plans(plans):
            self._plans = PlanBatch(plans)
        raws = self._plans.evaluate(cross, weights)
        if self._ego_rows:
            self.ego_notch.apply(raws, [(e.max_delay, e.n_table) for e in entries], self._ego_rows)
        self._level0 = raws
        background = self.settings.level_background and len(entries) > 1
        return self._stacker.stack(raws, [(e.level_step, e.n_levels) for e in entries], background, outs)

    def compute(self, frames, mic_ids, positions, position_sigmas=None, pairs=None, out=None):
        """
        Spatial likelihood (n_cells,) float32 in [-1, 1] of one packet.

        Parameters
        ----------
        frames : ndarray (n_mics, n_samples)
            The packet's samples of the microphones used.
        mic_ids : list[str]
            Unique id of each row (the lookup cache key).
        positions : ndarray (n_mics, 3)
            World-frame microphone positions, metres.
        position_sigmas : ndarray (n_mics,), ndarray (n_mics, 3, 3) or None
            1-sigma position uncertainty, metres, or full position covariances, m^2 (pair weights,
            ``delay_variances``; None = all exact).
        pairs : ndarray (n_pairs, 2) int or None
            Row pairs to use; None = every pair farther apart than ``min_separation`` (the dropped
            degenerate pairs are in ``last_dropped_pairs``).
        out : ndarray (n_cells,) float32 or None
            Array to write the result into (saves an allocation per packet on large grids).

        Raises ``ValueError`` on malformed input or when no usable pair remains.

        """
        t0 = time.perf_counter()
        frames, oriented, keys, weights, entries = self._prepare(frames, mic_ids, positions, position_sigmas,
                                                                 pairs)
        t1 = time.perf_counter()
        self._gather.use([e.index for e in entries], [e.n_levels * e.n_table for e in entries])
        tables = self.pair_energies(frames, oriented, entries, weights, self.row_latencies(mic_ids),
                                    self._gather.table_slots())
        t2 = time.perf_counter()
        n_cells = self.grid.n_cells
        if out is None:
            acc = np.empty(n_cells, dtype=np.float32)
        else:
            if out.shape != (n_cells,) or out.dtype != np.float32:
                raise ValueError(f'out must be a float32 array of shape ({n_cells},)')
            acc = out
        # level 0 of each pair (its weighted GCC-PHAT energy on the table), for callers that evaluate
        # further delays of the same packet (``SourceLocalizer``'s floor-reflection check)
        self.last_pair_tables = list(zip(entries, self._level0))
        self._gather(tables, acc)
        t3 = time.perf_counter()
        self.last_timing = {'lookup_s': t1 - t0, 'gcc_s': t2 - t1, 'gather_s': t3 - t2}
        return acc

    def compute_direct(self, frames, mic_ids, positions, position_sigmas=None, pairs=None, cells=None):
        """
        Compute the reference likelihood (n,) float64 of ``cells`` by the direct per-cell sum.

        For each cell and pair, ``E`` is summed over the frequency bins at the cell's exact delay —
        the paper's baseline (no table; the lookup cache is refreshed as in ``compute``).  Same
        weights and arguments as ``compute``; ``cells`` (n,) flat indices (None = all: slow).
        """
        frames, oriented, keys, weights, entries = self._prepare(frames, mic_ids, positions, position_sigmas,
                                                                 pairs)
        positions = np.asarray(positions, dtype=float)
        n_fft = frames.shape[1]
        bins = self._bins(n_fft)
        omegas = bin_omegas(bins, n_fft, self.sample_rate)
        cross = self._cross_spectra(frames, oriented, bins, self.row_latencies(mic_ids))
        cells = np.arange(self.grid.n_cells) if cells is None else np.asarray(cells, dtype=np.intp)
        centers = self.grid.centers()[cells] if cells.size > 65536 else self.grid.centers_of(cells)
        out = np.zeros(cells.size)
        for p, (a, b) in enumerate(oriented):
            tau = (np.linalg.norm(centers - positions[b], axis=1)
                   - np.linalg.norm(centers - positions[a], axis=1)) / self.speed_of_sound
            out += weights[p] * direct_energy(cross[p], omegas, tau)
        return out


def delay_variances(positions, uncertainty, cells) -> np.ndarray:
    """
    Per-microphone position variance along the directions to ``cells``, m^2 (n,): the pair weights' input.

    ``positions`` (n, 3) m; ``uncertainty`` None (all exact: zeros), (n,) 1-sigma m (``sigma^2``) or (n, 3, 3)
    covariances m^2 (``u^T C u`` averaged over the unit vectors ``u`` from the microphone to ``cells``
    (k, 3) m, i.e. ``trace(C M)`` with ``M`` the mean of ``u u^T``; cells closer than 1 um are left out;
    ``C = s I`` gives ``s``, as ``trace(M) = 1``).
    Raises ``ValueError`` for a wrong shape, a non-finite or negative sigma, or a non-finite covariance.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = positions.shape[0]
    if uncertainty is None:
        return np.zeros(n)
    u = np.asarray(uncertainty, dtype=float)
    if u.shape == (n, 3, 3):
        if not np.all(np.isfinite(u)):
            raise ValueError('position covariances must be finite')
        out = np.empty(n)
        for i in range(n):
            if np.array_equal(u[i], np.eye(3) * u[i, 0, 0]):  # isotropic: the variance of every direction
                out[i] = max(float(u[i, 0, 0]), 0.0)
                continue
            d = cells - positions[i]
            r = np.linalg.norm(d, axis=1)
            d = d[r > _MIN_UNIT_DISTANCE] / r[r > _MIN_UNIT_DISTANCE, None]
            m = d.T @ d / max(len(d), 1)
            out[i] = max(float(np.sum(u[i] * m)), 0.0)
        return out
    u = u.reshape(-1)
    if u.shape != (n,) or not np.all(np.isfinite(u)) or np.any(u < 0):
        raise ValueError(f'position_sigmas must be ({n},) finite values >= 0 m or ({n}, 3, 3) covariances')
    return u ** 2
