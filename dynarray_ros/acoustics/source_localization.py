# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The whole audio path: packet -> stream inclusion -> spatial likelihood -> evidence grid -> sources.

Used alike by the fusion node, the evaluation and the tests.  Every packet is either used or
skipped with a reason, and counted; nothing is guessed.  Channels with NaN/Inf samples are left
out of that packet (the packet is still used when two or more good known channels remain).
"""

from dataclasses import dataclass, field, replace
import math
import time
from typing import Optional

import numpy as np

from dynarray_ros.acoustics.evidence_grid import EvidenceGrid
from dynarray_ros.acoustics.floor_reflection import EnergyCache, FloorReflection
from dynarray_ros.acoustics.gcc_phat import DEFAULT_N_DELAYS
from dynarray_ros.acoustics.source_extraction import extract_sources, SourceCluster
from dynarray_ros.acoustics.spatial_likelihood import SpatialLikelihood
from dynarray_ros.acoustics.stream_inclusion import DEFAULT_MIN_SEPARATION, microphone_pairs, select_streams
from dynarray_ros.core.spatial_grid import check_grid_memory, GridSpec

COUNTER_NAMES = ('packets_in', 'packets_used', 'skipped_too_few_mics', 'skipped_no_valid_pair', 'bad_input',
                 'bad_channels', 'dropped_pairs', 'flat_measurements')

#: weight of a hypothesis's floor-image energy against its direct-path energy (``refine_sources``)
DEFAULT_IMAGE_WEIGHT = 0.5


def _offsets(grid, n, step):
    """Offsets (k, 3) m: ``n`` points per axis ``step`` m apart, centred; none along single-layer axes."""
    axes = []
    for i in range(3):
        if grid.shape[i] > 1:
            axes.append((np.arange(n) - (n - 1) / 2.0) * step)
        else:
            axes.append(np.zeros(1))
    return np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)


def refine_sources(grid: GridSpec, log_odds, clusters, floor: FloorReflection, subdivisions=3, separation=0.2,
                   per_cluster=4, max_clusters=8, max_cells=256, search_radius=0.02, search_step=0.01,
                   image_weight=DEFAULT_IMAGE_WEIGHT, cache: Optional[EnergyCache] = None):
    """
    Locate each cluster's source to sub-cell precision and rank the clusters by direct + floor-image energy.

    Why: a cell's likelihood is the largest energy over the delays its volume spans
    (``SpatialLikelihood``'s ``cell_response='max'``), so a pair's shell is a cell or two thick and
    shells that cross at a grazing angle leave a long cluster of cells at full evidence whose centroid
    can be far from where the delays actually meet; and a geometry with as many unknowns as TDOAs (two
    microphones moved to three places in 3D: three shells) meets in two or more points whose direct
    evidence is equal.  The summed GCC-PHAT tables of ``floor`` give the exact energy at any point: at
    its direct-path TDOAs and at its floor image's (every pair also hears the floor reflection, which
    a ghost intersection does not reproduce).  Its sum is the score of a source model with one floor
    reflection: each packet's GCC-PHAT energy at a delay taken as a log-likelihood, the score is the
    log-likelihood of a source at the point, summed over packets.

    For every cluster (the first ``max_clusters`` by ``L_c``; of each, its ``max_cells`` highest
    cells) the energy ``E = E_direct + image_weight * E_image`` is evaluated on ``subdivisions`` ** 3
    points per cell; up to ``per_cluster`` maxima at least ``separation`` apart are taken and each is
    refined on a cube of +-``search_radius`` at ``search_step``.  Each cluster is then placed at its best
    point (``centroid``; the weighted centroid is kept in ``weighted_centroid``), scored with ``E``
    (``score``) and given ``margin``: ``E`` minus the best ``E`` of every candidate point farther than
    ``separation`` from it (the score itself when there is none), the log-likelihood ratio of the
    hypothesis against its strongest distinct competitor.

    Parameters
    ----------
    grid : GridSpec
    log_odds : ndarray (n_cells,)
        The evidence the clusters were extracted from.
    clusters : list[SourceCluster]
        From ``extract_sources``.
    floor : FloorReflection
        The summed per-geometry GCC-PHAT tables of the packets behind ``log_odds``.
    subdivisions : int
        Points per cell edge (3: 3.3 cm apart on a 0.1 m grid, about a GCC-PHAT main lobe of path).
    separation : float
        m: candidate points closer than this count as one hypothesis.
    per_cluster, max_clusters, max_cells : int
        Work bounds.
    search_radius, search_step : float
        m, the final local search around each candidate.
    image_weight : float
        Weight of the floor-image energy against the direct path's (0: direct path only).  0.5: the
        reflected sound reaches the microphones weaker than the direct sound (longer path, floor
        absorption), so a hypothesis's image peak is expected lower than its direct peak; at the true
        sources of the evaluation's scenes the image energy was 0.3-0.5 of the direct one.
    cache : EnergyCache or None
        Keeps the energies of the points scored in the last call, so that a call after one more packet
        reads only the geometries that changed (the fusion node's case); same results to rounding.  Its
        ``image_weight`` must equal ``image_weight`` (None for 0), and it must serve one grid only.

    Returns
    -------
    list[SourceCluster]
        The refined clusters by ``score`` descending, then the unrefined rest by ``L_c``; ``clusters``
        unchanged when ``floor`` holds nothing.

    """
    clusters = list(clusters)
    if not clusters or floor.n_geometries == 0:
        return clusters
    lo = np.asarray(log_odds, dtype=float)
    sub = _offsets(grid, int(subdivisions), grid.resolution / int(subdivisions))
    n_fine = int(round(2 * search_radius / search_step)) + 1
    fine = _offsets(grid, n_fine, search_step)
    w = float(image_weight)
    if cache is None:
        cache = EnergyCache(w if w != 0.0 else None)
    elif cache.image_weight != (w if w != 0.0 else None):
        raise ValueError(f'the cache holds energies for image_weight {cache.image_weight}, '
                         f'refine_sources was asked for {w}')
    cache.start(floor)
    n_sub = len(sub)
    cell_key = ('cell', int(subdivisions))
    fine_key = ('fine', int(subdivisions), n_fine, float(search_step))

    def cell_points(keys):
        centres = grid.centers_of(np.array([key[1] for key in keys], dtype=np.intp))
        return list(centres[:, None, :] + sub[None, :, :])

    def fine_points(keys):
        return [cell_points([(None, key[1])])[0][key[2]] + fine for key in keys]

    head, tail = clusters[:max_clusters], clusters[max_clusters:]
    candidates = []      # (score, point (3,), cluster index)
    for k, c in enumerate(head):
        cells = c.cell_indices
        if cells.size > max_cells:
            cells = cells[np.argsort(-lo[cells], kind='stable')[:max_cells]]
        pts, e = cache.energy([(cell_key, int(i)) for i in cells], cell_points)
        for _ in range(int(per_cluster)):
            b = int(np.argmax(e))
            if not np.isfinite(e[b]):
                break
            q, eq = cache.energy([(fine_key, int(cells[b // n_sub]), b % n_sub)], fine_points)
            j = int(np.argmax(eq))
            candidates.append((float(eq[j]), q[j], k))
            e[np.linalg.norm(pts - pts[b], axis=1) < separation] = -np.inf
    scores = np.array([x[0] for x in candidates])
    points = np.array([x[1] for x in candidates])
    owner = np.array([x[2] for x in candidates])
    out = []
    for k, c in enumerate(head):
        mine = np.flatnonzero(owner == k)
        best = mine[np.argmax(scores[mine])]
        far = np.linalg.norm(points - points[best], axis=1) > separation
        rival = float(scores[far].max()) if far.any() else 0.0
        out.append(replace(c, centroid=points[best].copy(), weighted_centroid=c.centroid,
                           score=float(scores[best]), margin=float(scores[best]) - rival))
    out.sort(key=lambda x: -x.score)
    return out + tail


@dataclass
class PacketResult:
    """
    Outcome of one packet.

    Attributes
    ----------
    used : bool
        Whether the packet updated the evidence grid.
    reason : str
        Why it was skipped, or what was left out of it ('' when used in full).
    mic_ids : list[str]
        Microphones used.
    clusters : list[SourceCluster]
        Ranked source hypotheses after this packet (empty when not extracted).
    stats : dict
        Likelihood max/median/min, number of pairs, excluded channels, dropped pairs, timings (s).

    """

    used: bool
    reason: str = ''
    mic_ids: list = field(default_factory=list)
    clusters: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    @property
    def best(self) -> Optional[SourceCluster]:
        """The most likely source cluster, or None."""
        return self.clusters[0] if self.clusters else None


class SourceLocalizer:
    """
    GCC-PHAT spatial likelihood + log-odds evidence grid + source extraction for a dynamic array.

    Parameters
    ----------
    grid : GridSpec
        World-fixed grid.
    sample_rate : float
        Hz.
    speed_of_sound : float
        m/s.
    n_delays : int
        Minimum delays per pair's table (paper: 2000).
    band : (float, float) or None
        GCC-PHAT band in Hz.
    p_min, p_max : float
        Inverse sensor model range.
    forgetting : float
        Per-update forgetting of the evidence, [0, 1).
    fraction : float
        Extraction keeps cells >= ``fraction`` of the maximum log-odds.
    min_log_likelihood : float or None
        Acceptance threshold on a cluster's ``L_c``.
    move_tolerance : float
        Metres before a microphone's pairs' lookups are rebuilt.
    extract_every_packet : bool
        Run source extraction after every used packet (else call ``sources()``).
    scaling : {'median', 'minmax'}
        Inverse sensor model of ``EvidenceGrid``.
    expected_pairs : int or None
        Microphone pairs whose lookups may be held at once, for the memory check (``from_config`` uses
        ``n (n - 1) / 2`` of the array's ``n`` microphones; None: 1, which only refuses hopeless grids).
    memory_budget_bytes : int or None
        Budget of that check (None: half of ``MemAvailable``); a grid that does not fit raises
        ``spatial_grid.GridTooLargeError`` before anything is allocated.
    floor_height : float or None
        World z of the floor, m: near-tied clusters (mirror images across a flat array) are ordered by
        their floor-reflection evidence (``floor_reflection``); None disables that.
    mirror_tie : float
        With ``refine=False``: clusters whose peak log-odds is within this fraction of the best peak count
        as tied.
    refine : bool
        ``sources()`` places and ranks the clusters with ``refine_sources`` (sub-cell position, direct +
        floor-image GCC-PHAT score, ``margin``) when ``floor_height`` is set; False: the weighted
        centroids by ``L_c`` with the ``mirror_tie`` rule.
    refine_options : dict or None
        Keyword arguments of ``refine_sources``.
    likelihood_options : dict
        Further keyword arguments of ``SpatialLikelihood``.

    """

    def __init__(self, grid: GridSpec, sample_rate, speed_of_sound=343.0, n_delays=DEFAULT_N_DELAYS,
                 band=None, p_min=0.01, p_max=0.99, forgetting=0.0, fraction=0.9, min_log_likelihood=None,
                 move_tolerance=0.005, min_separation=DEFAULT_MIN_SEPARATION, extract_every_packet=True,
                 scaling='median', expected_pairs=None, memory_budget_bytes=None, floor_height=0.0,
                 mirror_tie=0.02, refine=True, refine_options=None, **likelihood_options):
        if not isinstance(grid, GridSpec):
            raise TypeError(f'grid must be a GridSpec, got {type(grid).__name__}')
        self.memory_bytes = check_grid_memory(grid, 1 if expected_pairs is None else int(expected_pairs),
                                              memory_budget_bytes)
        self.grid = grid
        self.sample_rate = float(sample_rate)
        self.fraction = float(fraction)
        self.min_log_likelihood = min_log_likelihood
        self.min_separation = float(min_separation)
        self.extract_every_packet = bool(extract_every_packet)
        self.likelihood = SpatialLikelihood(grid, sample_rate, speed_of_sound, n_delays=n_delays, band=band,
                                            move_tolerance=move_tolerance, min_separation=min_separation,
                                            **likelihood_options)
        self.evidence = EvidenceGrid(grid, p_min=p_min, p_max=p_max, forgetting=forgetting, scaling=scaling)
        self.floor = None if floor_height is None else FloorReflection(floor_height, speed_of_sound)
        self.mirror_tie = float(mirror_tie)
        self.refine = bool(refine)
        self.refine_options = dict(refine_options or {})
        # the node asks for sources after every packet: keep the scored points' energies between calls
        w = float(self.refine_options.get('image_weight', DEFAULT_IMAGE_WEIGHT))
        self._energy_cache = EnergyCache(w if w != 0.0 else None)
        self.last_mirror_check = None
        self._counters = dict.fromkeys(COUNTER_NAMES, 0)
        self.last_stamp = None
        self._likelihood_buffer = None

    @classmethod
    def from_config(cls, config, **overrides):
        """Build from an ArrayConfig-like object with ``sample_rate``, ``speed_of_sound`` and ``grid``."""
        kwargs = {'speed_of_sound': float(config.speed_of_sound)}
        n_mics = len(getattr(config, 'microphones', ()))
        if n_mics >= 2:
            kwargs['expected_pairs'] = n_mics * (n_mics - 1) // 2
        kwargs.update(overrides)
        return cls(config.grid, float(config.sample_rate), **kwargs)

    @property
    def counters(self):
        """Return the diagnostics counters as a dict name -> int (with ``lookup_rebuilds``)."""
        out = dict(self._counters)
        out['lookup_rebuilds'] = self.likelihood.n_lookup_rebuilds
        out['evidence_updates'] = self.evidence.n_updates
        return out

    def reset(self):
        """Clear the evidence grid (counters and cached lookups are kept)."""
        self.evidence.reset()
        if self.floor is not None:
            self.floor.reset()

    def sources(self):
        """
        Ranked source clusters of the current evidence (list[SourceCluster]).

        With ``refine`` (default) and a floor: ``refine_sources`` (sub-cell positions, ranked by direct +
        floor-image energy, with ``score`` and ``margin``).  Otherwise by ``L_c``, except that the clusters
        whose peak log-odds equal the first one's within the fraction
        ``mirror_tie`` (e.g. a source and its mirror image across a flat array) are put first, in the
        order of their floor-reflection evidence; ``last_mirror_check`` records that decision.
        """
        clusters = extract_sources(self.grid, self.evidence.log_odds, self.fraction, self.min_log_likelihood)
        self.last_mirror_check = None
        if self.floor is None or not clusters or self.floor.n_geometries == 0:
            return clusters
        lo = self.evidence.log_odds
        if self.refine:
            return refine_sources(self.grid, lo, clusters, self.floor, cache=self._energy_cache,
                                  **self.refine_options)
        if len(clusters) < 2:
            return clusters
        peaks = np.array([lo[c.cell_indices].max() for c in clusters])
        # tied with the first (highest L_c) cluster: equal peak evidence within mirror_tie
        tol = self.mirror_tie * abs(peaks[0])
        tied = [i for i in range(len(clusters)) if abs(peaks[i] - peaks[0]) <= tol]
        if len(tied) < 2:
            return clusters
        scores = {i: self.floor.score(clusters[i].centroid) for i in tied}
        order = sorted(tied, key=lambda i: -scores[i])
        self.last_mirror_check = {'tied': [clusters[i].centroid for i in tied],
                                  'peak_log_odds': [float(peaks[i]) for i in tied],
                                  'floor_scores': [scores[i] for i in tied]}
        rest = [i for i in range(len(clusters)) if i not in scores]
        # the tied clusters take the leading places in floor-evidence order, the others follow by L_c
        return [clusters[i] for i in order] + [clusters[i] for i in rest]

    def _skip(self, counter, reason, **extra):
        self._counters[counter] += 1
        return PacketResult(used=False, reason=reason, **extra)

    def process_packet(self, frames, channel_names, stamp, known_microphones):
        """
        Process one packet.

        Parameters
        ----------
        frames : ndarray (n_ch, n_samples) float
            Samples of every channel of the packet.
        channel_names : list[str]
            Name of each row.
        stamp : float
            Packet time in seconds (the caller's ``known_microphones`` must be valid at it).
        known_microphones : dict[str, KnownMicrophone]
            Microphones whose world positions are known at ``stamp``.

        Returns a ``PacketResult``; never raises for bad packet content (it is counted instead).

        """
        self._counters['packets_in'] += 1
        t0 = time.perf_counter()
        try:
            frames = np.asarray(frames, dtype=float)
        except (TypeError, ValueError) as err:
            return self._skip('bad_input', f'bad_input: frames are not numeric ({err})')
        names = list(channel_names)
        if frames.ndim != 2 or frames.shape[0] != len(names) or frames.shape[1] < 2:
            return self._skip('bad_input', f'bad_input: frames of shape {frames.shape} for {len(names)} '
                                           'channel names (need (n_ch, n_samples >= 2))')
        if len(set(names)) != len(names):
            return self._skip('bad_input', f'bad_input: duplicate channel names {names}')
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            stamp = math.nan
        if not math.isfinite(stamp):
            return self._skip('bad_input', f'bad_input: packet stamp {stamp!r} is not finite')
        self.last_stamp = stamp
        finite = np.isfinite(frames).all(axis=1)
        bad = [names[i] for i in np.flatnonzero(~finite)]
        notes = []
        if bad:
            self._counters['bad_channels'] += len(bad)
            notes.append(f'excluded non-finite channels {bad}')
        selection = select_streams(names, known_microphones, exclude=bad)
        if selection is None:
            usable = [n for n in names if n in known_microphones and n not in bad]
            return self._skip('skipped_too_few_mics',
                              f'too few microphones with known positions ({len(usable)}: {usable})'
                              + (f'; {notes[0]}' if notes else ''), mic_ids=usable)
        idx, mic_ids, positions, sigmas = selection
        pairs, dropped = microphone_pairs(mic_ids, positions, self.min_separation)
        if dropped:
            self._counters['dropped_pairs'] += len(dropped)
            desc = [f'{a}-{b} ({d * 1000:.2f} mm apart)' for a, b, d in dropped]
            notes.append('dropped degenerate pairs ' + ', '.join(desc))
        if pairs.shape[0] == 0:
            return self._skip('skipped_no_valid_pair', 'no valid microphone pair; ' + '; '.join(notes),
                              mic_ids=mic_ids)
        if self._likelihood_buffer is None:
            self._likelihood_buffer = np.empty(self.grid.n_cells, dtype=np.float32)
        likelihood = self.likelihood.compute(frames[idx], mic_ids, positions, sigmas, pairs=pairs,
                                             out=self._likelihood_buffer)
        t1 = time.perf_counter()
        informative = self.evidence.update(likelihood)
        if self.floor is not None and informative:
            self.floor.add(self.likelihood.last_pair_tables)
        t2 = time.perf_counter()
        if not informative:
            self._counters['flat_measurements'] += 1
            notes.append('flat likelihood (no evidence added)')
        self._counters['packets_used'] += 1
        clusters = self.sources() if self.extract_every_packet else []
        t3 = time.perf_counter()
        stats = {
            'n_pairs': int(pairs.shape[0]),
            'likelihood_max': float(likelihood.max()),
            'likelihood_min': float(likelihood.min()),
            'likelihood_median': float(np.median(likelihood[::max(1, likelihood.size // 8192)])),
            'excluded_channels': bad,
            'dropped_pairs': dropped,
            'pair_weights': dict(zip(self.likelihood.last_pair_ids,
                                     self.likelihood.last_pair_weights.tolist())),
            'time_likelihood_s': t1 - t0,
            'time_update_s': t2 - t1,
            'time_extract_s': t3 - t2,
        }
        stats.update({'time_' + k: v for k, v in self.likelihood.last_timing.items()})
        return PacketResult(used=True, reason='; '.join(notes), mic_ids=mic_ids, clusters=clusters,
                            stats=stats)
