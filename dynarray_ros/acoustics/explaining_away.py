# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Explaining away: further sources, found once the evidence of the sources already located is taken out.

Why: the extraction keeps the cells near the peak log-odds, and the refinement ranks what it keeps by its
direct + floor-image energy ``E``. A weaker second source holds 0.3-0.8 of the peak log-odds, so it is
not extracted, and its ``E`` does not tell it from a ghost: points where several of the first source's
shells cross score as much (``bench/model_mismatch.py``'s ``second`` condition, seeds 0-9: real second
sources 0.34-0.96 of the first source's ``E``; in one-source scenes other points up to 0.75).

Once a source is located, every pair's summed table holds its peaks at its direct and floor-image delays
(at the table's largest value within ``peak_reach`` m of path of each: the located position can be a
centimetre or two off). Setting those lobes (``lobe`` m of path each side) to the table's background, its
median, removes what the source explains (``floor_reflection.ResidualView``): a ghost made of its peaks
loses its energy, a second source keeps its own. What is left
is compared with what noise leaves, the residual energy at ``null_points`` random points of the grid (their
median, and 1.4826 times their median absolute deviation as a robust standard deviation). A candidate
whose residual energy lies ``detection_z`` of those deviations above the median, and is at least
``min_fraction`` of the first source's score, is a further source; it is explained away in turn and the
search repeats, up to ``further_sources`` times.

Candidates: the entries of the first's ambiguity set after the first (those scoring at least the
refinement's ``alternative_fraction`` of the best: a mirror of the first shares its delays and loses its
energy with it, another source of about the same energy keeps its own), the listed entries below that set
(at most ``candidates`` of them), and the highest local maxima of the log-odds at or above
``candidate_fraction`` of the peak, farther than the refinement's ``search_reach`` from every entry
(``peak_candidates``; at most ``candidates``). Each moves to the best point of a 3 x 3 x 3 lattice a
third of a cell apart; the ``CLIMBERS`` of highest residual energy that it moved climb on, step by step
on that lattice, up to ``climb_reach`` from where they started (a source 4-5 m from the microphones,
heard beside a nearer one, held its log-odds maximum 0.26 m below its energy peak); then each takes the
best point of a 3 x 3 x 3 lattice an eighth of a cell apart. One placed within ``search_reach`` of a
located source is dropped (where that source's position is a few centimetres off, the lobes miss part of its
peaks, and what is left of them is no further source).

A further source is an entry placed after the first's ambiguity set: its ``score`` is its residual energy
and its ``margin`` that energy minus the detection level (median + ``detection_z`` deviations), so >= 0.

The thresholds (``bench/model_mismatch.py``, our rooms, 2 + 2 microphones and the robot's 2 alone, seeds
0-29): over the seven one-source conditions (nominal, 1 cm offsets, cardioids, 10 cm extent, 0 dB SNR,
c +- 1.5 %, 420 localizations) the best candidate of a scene reached at most 6.5 deviations; in the
``second`` condition the further sources found were 7.2-14.0 deviations and 0.32-0.95 of the first
source's score. On seeds 30-59, which the thresholds were not chosen on, 6 of the 390 one-source
localizations with the wireless microphones listed a (false) further source (seed 34 in five conditions,
seed 46 once), none of the 390 with the robot's microphones alone. Those scored 7.2-9.5 deviations and
0.30-0.39 of the first source's score, overlapping the real second sources: no threshold on either
removes them without losing some of those. With the climb and the tied entries searched, 8 of the 780
one-source localizations with the wireless microphones (seeds 0-59, thirteen conditions) list one (seed 34
in seven: an entry of its ambiguity set 0.8-0.9 m from the source), none with the robot's alone; the
``second`` condition's first source is listed within 0.2 m in 58 of 60 scenes (55 before).
"""

from dataclasses import dataclass, replace
from typing import ClassVar, List, Optional, Tuple

import numpy as np

from dynarray_ros.acoustics.floor_reflection import ResidualView
from dynarray_ros.acoustics.peak_candidates import peak_candidates
from dynarray_ros.acoustics.source_extraction import SourceCluster
from dynarray_ros.acoustics.source_refinement import lattice_offsets, RefinementSettings
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

#: the random points the background is measured on are drawn from this seed: the same evidence gives the
#: same sources
NULL_SEED = 20261218
#: a median absolute deviation times this is the standard deviation of a normal distribution
MAD_TO_SIGMA = 1.4826
#: spacing of the coarse placement lattice, in cells (a third: about the GCC-PHAT main lobe's half width
#: in path, 3 cm, at 0.1 m cells), of the fine one around its best point (an eighth), and points per edge
COARSE_STEP, FINE_STEP, LATTICE_POINTS = 1.0 / 3.0, 1.0 / 8.0, 3
#: candidates of highest energy that climb, each round (the real sources whose log-odds peak was off
#: were among the round's three best)
CLIMBERS = 3


@dataclass(frozen=True)
class ExplainingAwaySettings:
    """Tunables of the search for further sources by explaining away (``tuning.explaining_away``)."""

    SECTION: ClassVar[str] = 'explaining_away'
    further_sources: int = tunable(2, 'sources beyond the first that are listed once the sources before them '
                                      'are explained away (0: none)', lo=0, hi=64)
    detection_z: float = tunable(7.0, 'a candidate is a source when its residual energy lies this many '
                                      'robust standard deviations above the residual at random points '
                                      '(one-source scenes reached 6.5, second sources 7.2-14.0)',
                                 lo=0, hi=1e6)
    min_fraction: float = tunable(0.15, "and when its residual energy is at least this fraction of the first "
                                        "source's score (what the lobes leave of a strong source whose "
                                        'position is off is a few percent of it; second sources seen: '
                                        '0.32-0.95)', lo=0, hi=1)
    candidate_fraction: float = tunable(0.2, 'local maxima of the log-odds at or above this fraction of the '
                                             'peak are candidates', lo=OPEN_MARGIN, hi=1)
    candidates: int = tunable(8, 'at most this many local maxima, and this many listed entries, are '
                                 'candidates', lo=0, hi=1000)
    lobe: float = tunable(0.03, "half width taken out around each of a located source's delays (one sample "
                                'at 11025 Hz: the GCC-PHAT main lobe)', 'm', lo=0, hi=1)
    peak_reach: float = tunable(0.06, "how far from a located source's delay its peak is looked for (its "
                                      'position can be a centimetre or two off)', 'm', lo=0, hi=1)
    climb_reach: float = tunable(0.3, "how far a candidate's placement climbs the residual energy from where "
                                      "it starts (a far source's log-odds peak lay 0.26 m from its "
                                      'energy peak)', 'm', lo=0, hi=10)
    null_points: int = tunable(512, 'random points of the grid the residual background is measured on',
                               lo=16, hi=1000000)
    level_lead: float = tunable(2.0, "a further source whose level (acoustics.source_level) is at least this "
                                     "many times the first's is put first (louder sources listed second "
                                     'were 1.58-13.9 times, the others 0.18-0.97, but a false one in '
                                     'the simulated world of the node tests 1.25-2; 0: never)', 'ratio',
                                lo=0, hi=1e6)

    def __post_init__(self):
        """Check every field against its declaration (the fields have no relations to check)."""
        check_settings(self)


@dataclass(frozen=True)
class ExplainingAwayReport:
    """
    What one search found: the background of its last round and the candidates' standing.

    Attributes
    ----------
    level, scale : float
        The last round's residual median and robust standard deviation at the random points.
    z : tuple of float
        Each round's best candidate, in deviations above ``level`` (the last one refused, below
        ``detection_z`` or ``min_fraction``, unless ``further_sources`` rounds all found one).
    found : int
        Further sources listed.
    ambiguity : int
        Entries of the first's ambiguity set left in it (those not found to be further sources), before
        the further sources in the list.

    """

    level: float
    scale: float
    z: Tuple[float, ...]
    found: int
    ambiguity: int = 1


def null_points(grid: GridSpec, n: int) -> np.ndarray:
    """``n`` random points (n, 3) m spread uniformly over the grid's cells (drawn from ``NULL_SEED``)."""
    rng = np.random.default_rng(NULL_SEED)
    cells = rng.integers(0, grid.n_cells, size=int(n))
    half = 0.5 * grid.resolution * (np.asarray(grid.shape) > 1)
    return grid.centers_of(cells) + rng.uniform(-1.0, 1.0, (int(n), 3)) * half


class _Residual:
    """Residual energies of one search: the store, the located sources and their ``ResidualView``."""

    def __init__(self, grid, floor, settings, weight, speed):
        self.grid, self.floor, self.settings, self.weight, self.speed = grid, floor, settings, weight, speed
        self.explained, self.view = [], None

    def explain(self, point):
        """Take the evidence of a source located at ``point`` (3,) m out of what follows."""
        point = np.asarray(point, dtype=float)
        self.explained.append(point)
        st = self.settings
        if self.view is None:
            self.view = ResidualView(self.floor, [point], st.lobe, st.peak_reach, self.speed)
        else:
            self.view = self.view.explaining(point)

    def background(self, points):
        """Median and robust standard deviation of the residual energy at ``points`` (n, 3) m."""
        e = self.view.energy(points, self.weight)
        level = float(np.median(e))
        return level, MAD_TO_SIGMA * float(np.median(np.abs(e - level)))

    def place(self, starts, reach):
        """
        Each of ``starts`` (k, 3) m moved to its best nearby point: points (k, 3) m, energies (k,).

        Every start takes the best point of the coarse lattice around it (3 x 3 x 3, a third of a cell
        apart). Of the ``CLIMBERS`` of highest energy, those that moved climb on (``_climb``) while they
        stay within ``reach`` m of their starts: a far source's log-odds peak can lie a few cells from its
        energy peak. Then every point takes the best of the fine lattice around it (an eighth of a cell
        apart). Each lattice is one call for all the points it moves: with many stored geometries the
        calls, not the points, cost most.
        """
        origin = np.asarray(starts, dtype=float).reshape(-1, 3)
        best, energy = self._lattice(origin, COARSE_STEP)
        top = np.argsort(-energy, kind='stable')[:CLIMBERS]
        top = top[np.any(best[top] != origin[top], axis=1)]
        if reach > 0.0 and len(top):
            best[top], energy[top] = self._climb(best[top], energy[top], origin[top], reach)
        return self._lattice(best, FINE_STEP)

    def _climb(self, points, energy, origin, reach):
        """
        Climb ``points`` (k, 3) m of ``energy`` (k,): the points reached (k, 3) m and their energies (k,).

        Each step takes the best point of the coarse lattice around a point while it beats that point and
        lies within ``reach`` m of its ``origin`` (k, 3) m.
        """
        best, energy = points.copy(), energy.copy()
        moving = np.ones(len(best), dtype=bool)
        for _ in range(_max_climb_steps(reach, self.grid.resolution)):
            idx = np.flatnonzero(moving)
            if not len(idx):
                break
            pts, e = self._lattice(best[idx], COARSE_STEP)
            ahead = (e > energy[idx]) & (np.linalg.norm(pts - origin[idx], axis=1) <= reach)
            best[idx[ahead]], energy[idx[ahead]] = pts[ahead], e[ahead]
            moving[idx[~ahead]] = False
        return best, energy

    def _lattice(self, centres, step):
        """Return the best point (k, 3) m and energy (k,) of each centre's lattice, ``step`` cells apart."""
        offsets = lattice_offsets(self.grid, LATTICE_POINTS, step * self.grid.resolution)
        pts = centres[:, None, :] + offsets[None, :, :]
        e = self.view.energy(pts.reshape(-1, 3), self.weight).reshape(len(centres), len(offsets))
        k = np.argmax(e, axis=1)
        rows = np.arange(len(centres))
        return pts[rows, k], e[rows, k]


def _max_climb_steps(reach, resolution):
    """Return how many coarse steps a climb of ``reach`` m may take (out and back along one axis)."""
    return int(np.ceil(2.0 * reach / (COARSE_STEP * resolution))) + 1


def _near_any(points, sources, reach):
    """(k,) bool: which of ``points`` (k, 3) m lie within ``reach`` m of one of ``sources`` (list of (3,))."""
    d = np.linalg.norm(points[:, None, :] - np.asarray(sources)[None, :, :], axis=2)
    return (d <= reach).any(axis=1)


def explain_away(grid: GridSpec, log_odds, floor, entries: List[SourceCluster],
                 settings: ExplainingAwaySettings, refinement: RefinementSettings = RefinementSettings(),
                 speed_of_sound: Optional[float] = None) -> Tuple[List[SourceCluster],
                                                                  Optional[ExplainingAwayReport]]:
    """
    ``entries`` with the further sources found by explaining away the located ones (module docstring).

    Parameters
    ----------
    grid : GridSpec
    log_odds : ndarray (n_cells,)
        The evidence ``entries`` were extracted from.
    floor : FloorReflection
        The summed tables ``entries`` were refined on.
    entries : list[SourceCluster]
        ``refine_sources`` output (best first, with ``score``).
    settings : ExplainingAwaySettings
    refinement : RefinementSettings
        Its ``alternative_fraction`` (the first's ambiguity set), ``search_reach`` (candidates' distance
        from the entries) and ``image_weight``.
    speed_of_sound : float or None
        m/s the entries were refined at (None: the store's).

    Returns
    -------
    (list[SourceCluster], ExplainingAwayReport or None)
        The first's ambiguity set, the further sources found (in the order found), then the other entries;
        the report is None when no search ran (nothing stored, no entries, the first not refined,
        ``further_sources`` 0).

    """
    entries = list(entries)
    lo = np.asarray(log_odds, dtype=float)
    if lo.shape != (grid.n_cells,) or not np.all(np.isfinite(lo)):
        raise ValueError(f'log_odds must be {grid.n_cells} finite values (one per cell), '
                         f'got shape {lo.shape}')
    if settings.further_sources == 0 or not entries or floor is None or floor.n_geometries == 0:
        return entries, None
    best = float(entries[0].score)
    if not np.isfinite(best):           # not refined: there is no energy to compare with
        return entries, None
    lead = [e for e in entries if np.isfinite(e.score) and e.score >= refinement.alternative_fraction * best]
    rest = [e for e in entries if not any(e is x for x in lead)]
    maxima = peak_candidates(grid, lo, entries, settings.candidate_fraction, refinement.search_reach,
                             settings.candidates, searched=0.0)
    # an entry of the first's ambiguity set that keeps its energy once the first is explained away is not
    # the first's other lobe (a mirror shares its delays) but a source of its own
    pool = lead[1:] + rest[:settings.candidates] + maxima
    nulls = null_points(grid, settings.null_points)
    residual = _Residual(grid, floor, settings, refinement.cache_weight, speed_of_sound)
    residual.explain(entries[0].centroid)
    found, taken, zs = [], [], []
    level = scale = float('nan')
    for _ in range(settings.further_sources):
        if not pool:
            break
        level, scale = residual.background(nulls)
        if not scale > 0.0:
            break
        points, energies = residual.place([c.centroid for c in pool], settings.climb_reach)
        # a candidate that the lattice moved next to a located source is that source's leftover, not another
        near = _near_any(points, residual.explained, refinement.search_reach)
        pool = [c for c, n in zip(pool, near) if not n]
        points, energies = points[~near], energies[~near]
        if not pool:
            break
        k = int(np.argmax(energies))
        zs.append((float(energies[k]) - level) / scale)
        if zs[-1] < settings.detection_z or energies[k] < settings.min_fraction * best:
            break
        origin = pool.pop(k)
        taken.append(origin)
        found.append(replace(origin, centroid=points[k].copy(), weighted_centroid=origin.centroid,
                             score=float(energies[k]),
                             margin=float(energies[k]) - (level + settings.detection_z * scale)))
        residual.explain(points[k])
    lead = [e for e in lead if not any(e is t for t in taken)]
    others = [e for e in rest if not any(e is t for t in taken)]
    report = ExplainingAwayReport(level, scale, tuple(zs), len(found), len(lead))
    return lead + found + others, report
