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
from typing import Mapping, Optional

import numpy as np

from dynarray_ros.acoustics.air import AirSettings
from dynarray_ros.acoustics.coarse_to_fine import BlockMeasurement, fuse_blocks, likelihood_for
from dynarray_ros.acoustics.ego_noise import EgoNoise
from dynarray_ros.acoustics.evidence_grid import EvidenceGrid, EvidenceSettings
from dynarray_ros.acoustics.explaining_away import explain_away, ExplainingAwaySettings
from dynarray_ros.acoustics.floor_reflection import EnergyCache
from dynarray_ros.acoustics.peak_candidates import peak_candidates
from dynarray_ros.acoustics.source_extraction import extract_sources, ExtractionSettings, SourceCluster
from dynarray_ros.acoustics.source_level import rank_by_level, SourceLevels
from dynarray_ros.acoustics.source_refinement import refine_sources, RefinementSettings, search_reach
from dynarray_ros.acoustics.speed_search import SpeedSearch
from dynarray_ros.acoustics.spatial_likelihood import LikelihoodSettings, SpatialLikelihood
from dynarray_ros.acoustics.stream_inclusion import microphone_pairs, select_streams
from dynarray_ros.core.median import median as sample_median
from dynarray_ros.core.spatial_grid import check_grid_memory, GridSpec
from dynarray_ros.core.tunables import settings_with

COUNTER_NAMES = ('packets_in', 'packets_used', 'skipped_too_few_mics', 'skipped_no_valid_pair', 'bad_input',
                 'bad_channels', 'dropped_pairs', 'flat_measurements')
#: the settings dataclasses of the pipeline, by their constructor keyword (and array-file section)
SETTINGS_CLASSES = {'likelihood': LikelihoodSettings, 'evidence': EvidenceSettings,
                    'extraction': ExtractionSettings, 'refinement': RefinementSettings, 'air': AirSettings,
                    'explaining_away': ExplainingAwaySettings}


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


def ego_noise_of(config) -> Optional[EgoNoise]:
    """Return the ``EgoNoise`` of an ArrayConfig-like object's ``ego_noise`` and robot microphones or None."""
    sources = getattr(config, 'ego_noise', None)
    if sources is None or len(sources) == 0:
        return None
    robot = {m.name: m.position for m in getattr(config, 'microphones', ()) if m.mount == 'robot'}
    return EgoNoise(robot, sources)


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
        m/s (the array file's); ``air`` may replace it.
    likelihood : LikelihoodSettings
        GCC-PHAT band, delay tables, cell response, lookup cache, degenerate-pair distance.
    evidence : EvidenceSettings
        Inverse sensor model and forgetting.
    extraction : ExtractionSettings
        Cluster fraction, acceptance threshold, extraction after every packet.
    refinement : RefinementSettings
        Floor-reflection store and sub-cell refinement: ``sources()`` places and ranks the clusters with
        ``refine_sources`` when both are on; refinement off: the weighted centroids by ``L_c`` with the
        ``mirror_tie`` rule; floor reflection off: by ``L_c`` alone.
    explaining_away : ExplainingAwaySettings
        With the refinement: further sources listed once the located ones are explained away
        (``acoustics.explaining_away``; ``last_explaining_away`` holds the last search's report).
    expected_pairs : int or None
        Microphone pairs whose lookups may be held at once, for the memory check (``from_config`` uses
        ``n (n - 1) / 2`` of the array's ``n`` microphones; None: 1, which only refuses hopeless grids).
    memory_budget_bytes : int or None
        Budget of that check (None: half of ``MemAvailable``); a grid that does not fit raises
        ``spatial_grid.GridTooLargeError`` before anything is allocated.
    latencies : mapping or None
        ``{microphone name: s}``: fixed channel delays removed before GCC-PHAT (``from_config``: the array
        file's ``latency`` keys); the floor-reflection store sees the corrected pair tables too.
    air : AirSettings
        The speed of sound from the air temperature instead of ``speed_of_sound`` (the ``speed_of_sound``
        attribute holds the one used), and the search around it (``speed_search``: ``SpeedSearch`` or
        None; its ``speed_of_sound`` is the speed of the last refined sources).
    ego_noise : EgoNoise or None
        The robot's ego-noise sources and microphones (base frame): their delays on each pair of robot
        microphones are notched out of its GCC-PHAT (``likelihood.ego_notch``; ``from_config``: the array
        file's ``ego_noise``).  None: no notch.

    """

    def __init__(self, grid: GridSpec, sample_rate, speed_of_sound=343.0,
                 likelihood: LikelihoodSettings = LikelihoodSettings(),
                 evidence: EvidenceSettings = EvidenceSettings(),
                 extraction: ExtractionSettings = ExtractionSettings(),
                 refinement: RefinementSettings = RefinementSettings(), expected_pairs=None,
                 memory_budget_bytes=None, latencies=None, air: AirSettings = AirSettings(),
                 ego_noise: Optional[EgoNoise] = None,
                 explaining_away: ExplainingAwaySettings = ExplainingAwaySettings()):
        if not isinstance(grid, GridSpec):
            raise TypeError(f'grid must be a GridSpec, got {type(grid).__name__}')
        for name, value in (('likelihood', likelihood), ('evidence', evidence), ('extraction', extraction),
                            ('refinement', refinement), ('air', air), ('explaining_away', explaining_away)):
            if not isinstance(value, SETTINGS_CLASSES[name]):
                raise TypeError(f'{name} must be {SETTINGS_CLASSES[name].__name__}, '
                                f'got {type(value).__name__}')
        self.memory_bytes = check_grid_memory(grid, 1 if expected_pairs is None else int(expected_pairs),
                                              memory_budget_bytes)
        self.grid = grid
        self.sample_rate = float(sample_rate)
        self.extraction = extraction
        self.refinement = refinement
        self.explaining_away = explaining_away
        self.last_explaining_away = None
        self.min_separation = float(likelihood.min_separation)
        self.speed_of_sound = speed_of_sound = air.speed_of_sound(speed_of_sound)
        # full resolution, or coarse to fine (``likelihood.coarse_to_fine`` on a large enough grid)
        if ego_noise is not None and not isinstance(ego_noise, EgoNoise):
            raise TypeError(f'ego_noise must be EgoNoise or None, got {type(ego_noise).__name__}')
        ego_lags = None if ego_noise is None else ego_noise.lags(speed_of_sound)
        self.likelihood = likelihood_for(grid, sample_rate, speed_of_sound, likelihood, latencies=latencies,
                                         ego_lags=ego_lags)
        self.evidence = EvidenceGrid.from_settings(grid, evidence)
        self.floor = refinement.floor_store(speed_of_sound)
        # the levels PHAT takes out, beside the floor store and for as many geometries
        self.levels = (None if self.floor is None
                       else SourceLevels(sample_rate, speed_of_sound, self.floor.max_geometries))
        self.speed_search = (SpeedSearch(speed_of_sound, air.speed_range, air.speed_step,
                                         refinement.cache_weight) if air.estimate_speed else None)
        # the node asks for sources after every packet: keep the scored points' energies between calls
        self._energy_cache = EnergyCache(refinement.cache_weight)
        self.last_mirror_check = None
        self._counters = dict.fromkeys(COUNTER_NAMES, 0)
        self.last_stamp = None
        self._likelihood_buffer = None

    @classmethod
    def from_config(cls, config, tuning: Optional[Mapping[str, Mapping]] = None, **overrides):
        """
        Build from an ArrayConfig-like object with ``sample_rate``, ``speed_of_sound`` and ``grid``.

        Each settings section comes from the array file's ``tuning`` (``config.settings``, when the object
        has it) with the values of ``tuning[<section>]`` applied on top (e.g. node parameters), checked
        and named ``<section>.<key>`` when bad; the microphones' ``latency`` values (when the object has
        ``latencies``) are removed from their channels; the ``ego_noise`` sources (when it has them) and its
        robot-mounted microphones give the ``ego_noise``; ``overrides`` are further constructor keywords.
        """
        tuning = dict(tuning or {})
        unknown = set(tuning) - set(SETTINGS_CLASSES)
        if unknown:
            raise ValueError(f'unknown settings sections {sorted(unknown)} '
                             f'(known: {", ".join(SETTINGS_CLASSES)})')
        kwargs = {'speed_of_sound': float(config.speed_of_sound),
                  'latencies': dict(getattr(config, 'latencies', {})), 'ego_noise': ego_noise_of(config)}
        n_mics = len(getattr(config, 'microphones', ()))
        if n_mics >= 2:
            kwargs['expected_pairs'] = n_mics * (n_mics - 1) // 2
        for name, settings_class in SETTINGS_CLASSES.items():
            base = config.settings(settings_class) if hasattr(config, 'settings') else settings_class()
            kwargs[name] = settings_with(base, tuning.get(name, {}), name)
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
            self.levels.reset()

    def sources(self, log_odds=None, floor=None, cache=None):
        """
        Ranked source clusters of the current evidence (list[SourceCluster]).

        ``log_odds`` (n_cells,), ``floor`` (FloorReflection) and its ``cache`` (EnergyCache): extract from
        and score with these instead of the own evidence and store (a team's: ``acoustics.team_member``).

        With refinement (default) and a floor: ``refine_sources`` (sub-cell positions, ranked by direct +
        floor-image energy, with ``score`` and ``margin``), the first's ambiguity set followed by the further
        sources explaining away finds (``acoustics.explaining_away``), then the other clusters, each with its
        ``level`` and a further source ``explaining_away.level_lead`` times louder than the first put first
        (``acoustics.source_level``; not for a team's evidence, whose levels are not shared).  Otherwise
        by ``L_c``, except that the clusters whose peak log-odds equal the first one's within the fraction
        ``mirror_tie`` (e.g. a source and its mirror image across a flat array) are put first, in the order
        of their floor-reflection evidence; ``last_mirror_check`` records that decision.
        """
        ex = self.extraction
        log_odds = self.evidence.log_odds if log_odds is None else log_odds
        levels = self.levels if floor is None else None
        floor, cache = (self.floor, self._energy_cache) if floor is None else (floor, cache)
        clusters = extract_sources(self.grid, log_odds, ex.cluster_fraction, ex.min_log_likelihood)
        self.last_mirror_check = self.last_explaining_away = None
        if floor is None or not clusters or floor.n_geometries == 0:
            return clusters
        if self.refinement.enabled:
            return self._refined(clusters, log_odds, floor, cache, levels)
        return self._mirror_ranked(clusters, log_odds, floor)

    def _refined(self, clusters, lo, floor, cache, levels=None):
        """
        ``_refined_at`` the configured speed of sound, or at the best of ``speed_search``'s speeds.

        Then the further sources that explaining away the first finds, at that speed, and with ``levels``
        (``SourceLevels``) every entry's level and the rank it gives (``_leveled``).
        """
        if self.speed_search is None:
            refined, speed = self._refined_at(clusters, lo, floor, cache), None
        else:
            refined = self.speed_search.best(lambda f, c: self._refined_at(clusters, lo, f, c), floor, cache)
            speed = self.speed_search.speed_of_sound
        out, self.last_explaining_away = explain_away(self.grid, lo, floor, refined, self.explaining_away,
                                                      self.refinement, speed)
        return self._leveled(out, self.last_explaining_away, levels, speed)

    def _leveled(self, entries, report, levels, speed):
        """``entries`` leveled at ``speed`` m/s, the loudest further source first (``rank_by_level``)."""
        if levels is None or not levels.n_geometries or not entries:
            return entries
        values = levels.levels([e.centroid for e in entries], speed)
        entries = [replace(e, level=float(v)) for e, v in zip(entries, values)]
        if report is None:
            return entries
        return rank_by_level(entries, values, report.ambiguity, report.found, self.explaining_away.level_lead)

    def _refined_at(self, clusters, lo, floor, cache):
        """``refine_sources`` of the clusters and of the ``peak_candidates`` beside them (that module)."""
        rs = self.refinement
        head = clusters[:rs.max_clusters]
        extra = peak_candidates(self.grid, lo, head, rs.peak_fraction, search_reach(head, rs),
                                rs.peak_candidates, searched=rs.search_fraction)
        if extra:
            refined = refine_sources(self.grid, lo, head + extra, floor,
                                     replace(rs, max_clusters=len(head) + len(extra)), cache=cache)
            listable = rs.alternative_fraction * refined[0].score
            extra = [c for c in extra if any(e.cell_indices is c.cell_indices and e.score >= listable
                                             for e in refined)]
        # only the candidates that compete are refined with the clusters (and count in their margins)
        refined = refine_sources(self.grid, lo, head + extra, floor,
                                 replace(rs, max_clusters=len(head) + len(extra)), cache=cache)
        listable = rs.alternative_fraction * refined[0].score
        candidate = {id(c.cell_indices) for c in extra}
        kept = [c for c in refined if id(c.cell_indices) not in candidate or c.score >= listable]
        # a candidate holds one cell of less evidence: it displaces a cluster only by a clear lead
        kept.sort(key=lambda c: -(c.score / rs.peak_lead if id(c.cell_indices) in candidate else c.score))
        return kept + clusters[rs.max_clusters:]

    def _mirror_ranked(self, clusters, lo, floor):
        """Put the clusters tied with the first (``mirror_tie``, peaks in ``lo``) first by floor evidence."""
        if len(clusters) < 2:
            return clusters
        peaks = np.array([lo[c.cell_indices].max() for c in clusters])
        tol = self.refinement.mirror_tie * abs(peaks[0])
        tied = [i for i in range(len(clusters)) if abs(peaks[i] - peaks[0]) <= tol]
        if len(tied) < 2:
            return clusters
        scores = {i: floor.score(clusters[i].centroid) for i in tied}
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

    def _checked_input(self, frames, channel_names, stamp):
        """``(frames (n_ch, n) float, names, stamp s)`` of a well-formed packet, or the skip reason (str)."""
        try:
            frames = np.asarray(frames, dtype=float)
        except (TypeError, ValueError) as err:
            return f'bad_input: frames are not numeric ({err})'
        names = list(channel_names)
        if frames.ndim != 2 or frames.shape[0] != len(names) or frames.shape[1] < 2:
            return (f'bad_input: frames of shape {frames.shape} for {len(names)} channel names (need (n_ch, '
                    f'n_samples >= 2))')
        if len(set(names)) != len(names):
            return f'bad_input: duplicate channel names {names}'
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            stamp = math.nan
        if not math.isfinite(stamp):
            return f'bad_input: packet stamp {stamp!r} is not finite'
        return frames, names, stamp

    def process_packet(self, frames, channel_names, stamp, known_microphones, extract=None):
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
        extract : bool or None
            Extract the sources after the packet (None: ``extraction.every_packet``; a caller that
            schedules extractions itself passes False and calls ``sources()``).

        Returns a ``PacketResult``; never raises for bad packet content (it is counted instead).

        """
        self._counters['packets_in'] += 1
        t0 = time.perf_counter()
        checked = self._checked_input(frames, channel_names, stamp)
        if isinstance(checked, str):
            return self._skip('bad_input', checked)
        frames, names, stamp = checked
        self.last_stamp = stamp
        bad = [names[i] for i in np.flatnonzero(~np.isfinite(frames).all(axis=1))]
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
        if any(known_microphones[m].covariance is not None for m in mic_ids):  # full covariances weigh pairs
            sigmas = np.array([known_microphones[m].position_covariance() for m in mic_ids])
        pairs, dropped = microphone_pairs(mic_ids, positions, self.min_separation)
        if dropped:
            self._counters['dropped_pairs'] += len(dropped)
            desc = [f'{a}-{b} ({d * 1000:.2f} mm apart)' for a, b, d in dropped]
            notes.append('dropped degenerate pairs ' + ', '.join(desc))
        if pairs.shape[0] == 0:
            return self._skip('skipped_no_valid_pair', 'no valid microphone pair; ' + '; '.join(notes),
                              mic_ids=mic_ids)
        extract = self.extraction.every_packet if extract is None else bool(extract)
        return self._fuse(frames[idx], mic_ids, positions, sigmas, pairs, dropped, bad, notes, t0, extract)

    def _measure(self, frames, mic_ids, positions, sigmas, pairs):
        """Return the packet's likelihood (n_cells,) float32, or its ``BlockMeasurement`` (coarse to fine)."""
        if not isinstance(self.likelihood, SpatialLikelihood):
            return self.likelihood.compute(frames, mic_ids, positions, sigmas, pairs=pairs,
                                           evidence=self.evidence)
        if self._likelihood_buffer is None:
            self._likelihood_buffer = np.empty(self.grid.n_cells, dtype=np.float32)
        return self.likelihood.compute(frames, mic_ids, positions, sigmas, pairs=pairs,
                                       out=self._likelihood_buffer)

    def _fuse(self, frames, mic_ids, positions, sigmas, pairs, dropped, bad, notes, t0, extract):
        """Likelihood of the selected channels into the evidence (and floor store); the ``PacketResult``."""
        measured = self._measure(frames, mic_ids, positions, sigmas, pairs)
        t1 = time.perf_counter()
        if isinstance(measured, BlockMeasurement):
            informative = fuse_blocks(self.evidence, measured)
            extremes = (measured.max, measured.min)
            median = measured.median(self.evidence.background_cells)   # kept from the update
        else:
            informative = self.evidence.update(measured)
            f_max, f_min, median = self.evidence.last_statistics         # the update's own passes
            extremes = (f_max, f_min)
            if not math.isfinite(median):                                 # 'minmax' scaling takes none
                median = sample_median(measured[self.evidence.background_cells])
        if self.floor is not None and informative:
            tables = self.likelihood.last_pair_tables
            self.floor.add(tables, (positions, sigmas))
            self.levels.add([lookup for lookup, _ in tables], self.likelihood.last_cross_power)
        t2 = time.perf_counter()
        if not informative:
            self._counters['flat_measurements'] += 1
            notes.append('flat likelihood (no evidence added)')
        self._counters['packets_used'] += 1
        clusters = self.sources() if extract else []
        t3 = time.perf_counter()
        stats = {
            'n_pairs': int(pairs.shape[0]),
            'likelihood_max': extremes[0],
            'likelihood_min': extremes[1],
            'likelihood_median': median,
            'excluded_channels': bad,
            'dropped_pairs': dropped,
            'pair_weights': dict(zip(self.likelihood.last_pair_ids,
                                     self.likelihood.last_pair_weights.tolist())),
            'refined_cells': int(measured.cells.size) if isinstance(measured, BlockMeasurement) else None,
            'time_likelihood_s': t1 - t0,
            'time_update_s': t2 - t1,
            'time_extract_s': t3 - t2,
        }
        stats.update({'time_' + k: v for k, v in self.likelihood.last_timing.items()})
        return PacketResult(used=True, reason='; '.join(notes), mic_ids=mic_ids, clusters=clusters,
                            stats=stats)
