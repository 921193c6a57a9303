# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Sub-cell source refinement: each cluster placed and ranked by its direct + floor-image GCC-PHAT energy.

Why: a cell's likelihood is the largest energy over the delays its volume spans
(``SpatialLikelihood``'s ``cell_response='max'``), so a pair's shell is a cell or two thick and shells
that cross at a grazing angle leave a long cluster of cells at full evidence whose centroid can be far
from where the delays actually meet; and a geometry with as many unknowns as TDOAs (two microphones
moved to three places in 3D: three shells) meets in two or more points whose direct evidence is equal.
The summed GCC-PHAT tables of a ``FloorReflection`` give the exact energy at any point: at its
direct-path TDOAs and at its floor image's (every pair also hears the floor reflection, which a ghost
intersection does not reproduce).  Its sum is the score of a source model with one floor reflection:
each packet's GCC-PHAT energy at a delay taken as a log-likelihood, the score is the log-likelihood of
a source at the point, summed over packets.

For every cluster (the first ``max_clusters`` by ``L_c``), its cells and the cells around it at or above
``search_fraction`` of the peak log-odds (within ``search_reach``, or ``search_spread`` times the refined
clusters' spread where the evidence is scattered; nearer to it than to another refined cluster; of all
these its ``max_cells`` highest), the energy ``E = E_direct + image_weight * E_image`` is
evaluated on ``subdivisions ** 3`` points per cell (default 4 per edge, 2.5 cm apart on a 0.1 m grid:
where a pair's microphones lie on both sides of the source its path difference changes by up to twice a
point's displacement, so a direct-path energy peak can be 1.5-3 cm wide in space, and a coarser lattice
can step over it and start the local search at another intersection of the shells);
up to ``per_cluster`` maxima at least ``separation`` apart are taken and each is refined on a cube of
+-``search_radius`` at ``search_step``.  Each cluster is then placed at its best point (``centroid``; the
weighted centroid is kept in ``weighted_centroid``), scored with ``E`` (``score``) and given ``margin``:
``E`` minus the best ``E`` of every candidate point farther than ``separation`` from it (the score
itself when there is none), the log-likelihood ratio of the hypothesis against its strongest distinct
competitor.  A cluster's other candidates scoring at least ``alternative_fraction`` of the best score are
listed as well, as entries with the same cells: where the data cannot tell two points of one cluster apart (a
source and its mirror image across a flat array, two exact intersections), both are reported, with small
margins, rather than one of them with confidence.

Where some microphone claims a position uncertainty, each placed entry scoring at least
``alternative_fraction`` of the best score is then moved by ``delay_fit.fit_position`` (``delay_fit``):
the source and those microphones' offsets fitted to the pairs' GCC-PHAT peaks near the point, each
offset held to its claimed covariance.  ``score`` and ``margin`` stay the lattice point's.
"""

from dataclasses import dataclass, replace
from typing import ClassVar, List, Optional

import numpy as np
from scipy.spatial import cKDTree

from dynarray_ros.acoustics.delay_fit import fit_positions
from dynarray_ros.acoustics.floor_reflection import EnergyCache, FloorReflection
from dynarray_ros.acoustics.source_extraction import SourceCluster
from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

#: weight of a hypothesis's floor-image energy against its direct-path energy
DEFAULT_IMAGE_WEIGHT = 0.5
# m: a cell exactly ``search_reach`` from a cluster's cell counts as within it despite rounding
_EPS = 1e-9


@dataclass(frozen=True)
class RefinementSettings:
    """Tunables of the sub-cell refinement and of the floor-reflection store (``tuning.refinement``)."""

    SECTION: ClassVar[str] = 'refinement'
    enabled: bool = tunable(True, 'place and rank the clusters by direct + floor-image energy (else weighted '
                                  'centroids by L_c, mirror ties broken by floor evidence)')
    floor_reflection: bool = tunable(True, 'keep the summed GCC-PHAT tables for the floor-reflection '
                                           'evidence (off: clusters by L_c only)')
    floor_height: float = tunable(0.0, 'world z of the floor', 'm', lo=-100, hi=100)
    mirror_tie: float = tunable(0.02, 'without refinement: clusters whose peak log-odds is within this '
                                      'fraction of the best peak count as tied', lo=0, hi=1)
    subdivisions: int = tunable(4, 'points per cell edge (4: 2.5 cm apart on a 0.1 m grid, finer than the '
                                   '1.5-3 cm width of a direct-path energy peak)', lo=1, hi=16)
    separation: float = tunable(0.2, 'candidate points closer than this count as one hypothesis', 'm',
                                lo=0, hi=100)
    per_cluster: int = tunable(4, 'candidate maxima taken per cluster', lo=1, hi=64)
    max_clusters: int = tunable(8, 'clusters refined (the first by L_c; the rest follow unrefined)',
                                lo=1, hi=1000)
    max_cells: int = tunable(256, 'highest cells of a cluster scored', lo=1, hi=1000000)
    search_fraction: float = tunable(0.7, "cells at or above this fraction of the peak log-odds that lie "
                                          "within search_reach of a cluster (and nearer to it than to any "
                                          "other) are scored with it (1: the cluster's own cells only)",
                                     lo=0, hi=1)
    search_reach: float = tunable(0.3, "how far from a cluster's cells its search extends (at least)", 'm',
                                  lo=0, hi=100)
    search_height: float = tunable(1.5, "the search extends this far above and below a cluster's cells "
                                        '(where farther than its reach) when the microphones span at least '
                                        'min_height_span in height: with a source far from them the '
                                        'direct paths fix its height least, the log-odds keep a second '
                                        'lobe above or below it, and the floor image decides between them '
                                        '(0: the reach only)', 'm', lo=0, hi=100)
    min_height_span: float = tunable(0.2, 'least height range of the microphones for the taller search: '
                                          'microphones at one height hear a point and its mirror image '
                                          'across their plane alike, so both lobes are extracted '
                                          'together', 'm', lo=0, hi=100)
    search_spread: float = tunable(0.5, "the search extends to this multiple of the refined clusters' spread "
                                        '(their L_c-weighted rms distance from their weighted mean) where '
                                        'that is farther than search_reach: packets that disagree on the '
                                        'position break the evidence into scattered clusters (0: '
                                        'search_reach only)', lo=0, hi=100)
    alternative_fraction: float = tunable(0.9, "a cluster's other candidate points (farther than separation "
                                               'from its best) scoring at least this fraction of the best '
                                               'score of all are listed too, as clusters of the same cells '
                                               '(1.01: never)', lo=0, hi=1.01)
    peak_candidates: int = tunable(0, 'local maxima of the log-odds away from the clusters also refined as '
                                      'one-cell clusters, reported when they score alternative_fraction of '
                                      'the best (acoustics.peak_candidates; 0: none; 8 helps a mismatched '
                                      'model but lowers the margins of ambiguous geometries)', lo=0, hi=1000)
    peak_fraction: float = tunable(0.5, 'those maxima at or above this fraction of the peak log-odds',
                                   lo=OPEN_MARGIN, hi=1)
    peak_lead: float = tunable(1.0, 'a peak candidate ranks above a cluster only when it scores this many '
                                    'times the cluster (1: by score alone; above 1 a cluster kept first has '
                                    'a negative margin)', lo=1, hi=10)
    search_radius: float = tunable(0.02, 'half width of the local search around each candidate', 'm',
                                   lo=0, hi=1)
    search_step: float = tunable(0.01, 'spacing of the local search points', 'm', lo=1e-4, hi=1)
    image_weight: float = tunable(DEFAULT_IMAGE_WEIGHT, "weight of the floor-image energy against the direct "
                                  "path's (0: direct path only); the reflection arrives weaker than the "
                                  "direct sound (longer path, floor absorption)", lo=0, hi=10)
    max_geometries: int = tunable(64, 'microphone geometries whose tables are kept (oldest dropped)',
                                  lo=1, hi=100000)
    neighbourhood: float = tunable(0.06, 'half width of the cube searched for the best direct energy when '
                                         'a mirror tie is scored', 'm', lo=0, hi=1)
    neighbourhood_step: float = tunable(0.02, 'spacing of the points in that cube', 'm', lo=1e-4, hi=1)
    image_separation: float = tunable(0.06, "path difference below which a pair's floor-image TDOA is not "
                                            'counted (two samples at 11025 Hz, the GCC-PHAT main lobe)', 'm',
                                      lo=0, hi=1)
    delay_fit: bool = tunable(True, 'where a microphone claims a position uncertainty, fit the position of '
                                    'each entry scoring alternative_fraction of the best and those '
                                    "microphones' offsets to the pairs' GCC-PHAT peaks (acoustics.delay_fit; "
                                    'with every position exact nothing changes)')
    fit_window: float = tunable(6e-5, "how far from a pair's predicted delay its peak is looked for (two "
                                      'thirds of a sample at 11025 Hz: a microphone 1 cm off shifts a delay '
                                      'by up to 29 us; a wider window reaches other peaks)', 's',
                                lo=1e-6, hi=0.01)
    fit_delay_sigma: float = tunable(2.5e-5, "spread of a peak's delay about the true one: weighs the delays "
                                             "against the offsets' prior", 's', lo=1e-7, hi=0.01)
    fit_max_shift: float = tunable(0.1, 'a fit moving an entry farther than this is discarded (the lattice '
                                        'point kept)', 'm', lo=0, hi=10)

    def __post_init__(self):
        """Check every field against its declaration, then that the local search step fits its cube."""
        check_settings(self)
        if self.search_radius > 0 and self.search_step > 2 * self.search_radius:
            raise ValueError(f'search_step {self.search_step:g} m exceeds the search cube '
                             f'(2 x search_radius = {2 * self.search_radius:g} m)')

    @property
    def cache_weight(self) -> Optional[float]:
        """The image weight in ``EnergyCache``'s convention (None: the direct path only)."""
        return self.image_weight if self.image_weight != 0.0 else None

    def floor_store(self, speed_of_sound) -> Optional[FloorReflection]:
        """Return an empty ``FloorReflection`` with these settings (None when ``floor_reflection`` is off)."""
        if not self.floor_reflection:
            return None
        return FloorReflection(self.floor_height, speed_of_sound, max_geometries=self.max_geometries,
                               neighbourhood=self.neighbourhood, step=self.neighbourhood_step,
                               image_separation=self.image_separation)


def lattice_offsets(grid, n, step):
    """Offsets (k, 3) m: ``n`` points per axis ``step`` m apart, centred; none along single-layer axes."""
    axes = []
    for i in range(3):
        if grid.shape[i] > 1:
            axes.append((np.arange(n) - (n - 1) / 2.0) * step)
        else:
            axes.append(np.zeros(1))
    return np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)


class _CandidatePoints:
    """
    The point sets ``EnergyCache`` scores: sub-cell points of a cell, fine search cubes around one of them.

    Keys: ``(cell_key, cell)`` names the ``subdivisions ** 3`` points of a cell; ``(fine_key, cell, j)``
    the search cube around sub-cell point ``j`` of ``cell``.
    """

    def __init__(self, grid: GridSpec, settings: RefinementSettings):
        subdivisions = int(settings.subdivisions)
        self.grid = grid
        self.sub = lattice_offsets(grid, subdivisions, grid.resolution / subdivisions)
        n_fine = int(round(2 * settings.search_radius / settings.search_step)) + 1
        self.fine = lattice_offsets(grid, n_fine, settings.search_step)
        self.cell_key = ('cell', subdivisions)
        self.fine_key = ('fine', subdivisions, n_fine, float(settings.search_step))

    def cells(self, keys):
        """Sub-cell points of the cells named by ``keys``: list of (n_sub, 3) arrays, m."""
        centres = self.grid.centers_of(np.array([key[1] for key in keys], dtype=np.intp))
        return list(centres[:, None, :] + self.sub[None, :, :])

    def cubes(self, keys):
        """Search cubes of the sub-cell points named by ``keys``: list of (n_fine, 3) arrays, m."""
        return [self.cells([(None, key[1])])[0][key[2]] + self.fine for key in keys]


def cluster_spread(clusters) -> float:
    """
    L_c-weighted rms distance (m) of the ``clusters``' centroids from their weighted mean (0 for one).

    Why: where the packets agree on the source the evidence above the extraction's cut is one compact
    cluster (or a source and its mirror); where they disagree (a far source, low SNR, a physics the model
    does not assume) it breaks into clusters scattered over a metre or more, and the source's own cell can
    lie half a metre from the nearest of them, below the cut. Their spread is the scale of that
    disagreement.
    """
    if len(clusters) < 2:
        return 0.0
    c = np.array([x.centroid for x in clusters], dtype=float)
    w = np.array([max(float(x.log_likelihood), 0.0) for x in clusters])
    if not w.sum() > 0.0:
        return 0.0
    mean = (w[:, None] * c).sum(axis=0) / w.sum()
    return float(np.sqrt((w * ((c - mean) ** 2).sum(axis=1)).sum() / w.sum()))


def search_reach(head, settings: RefinementSettings) -> float:
    """How far (m) the search extends from the refined clusters ``head``: ``search_reach`` or the spread's."""
    return max(float(settings.search_reach), float(settings.search_spread) * cluster_spread(head))


def _search_cells(grid, log_odds, head, settings, height_span=0.0):
    """
    Cells (flat indices) scored for each cluster of ``head``: its own plus its share of the cells around.

    Why: the log-odds of a cell count how often packets put the source there, the summed energies how
    strongly they did; in a reverberant room with the source far from every microphone the source's own
    cell can fall just below the extraction's cut (0.8 of the peak, say) while a neighbouring cell one to
    three cells away stays above it. A cell at or above ``search_fraction`` of the peak within the reach
    (``search_reach``, farther where the clusters are scattered: ``search_reach()``) of a refined cluster's
    cells, and nearer to it than to any other refined cluster, is scored with it; so are the cells of the
    clusters beyond ``max_clusters`` (which stay listed, unrefined). Vertically the reach is
    ``search_height`` where the microphones' ``height_span`` (m) is at least ``min_height_span``.
    """
    own = [c.cell_indices for c in head]
    reach = search_reach(head, settings)
    if settings.search_fraction >= 1.0 or reach <= 0.0:
        return own
    head_cells = np.concatenate(own)
    owner_of = np.repeat(np.arange(len(own)), [len(c) for c in own])
    extra = np.flatnonzero(log_odds >= settings.search_fraction * log_odds.max())
    extra = extra[~np.isin(extra, head_cells)]
    if not extra.size:
        return own
    centres = grid.centers_of(extra)
    head_centres = grid.centers_of(head_cells)
    tall = settings.search_height if height_span >= settings.min_height_span else 0.0
    bounds = np.array([reach, reach, max(reach, float(tall))])
    near = np.all((centres >= head_centres.min(axis=0) - bounds)
                  & (centres <= head_centres.max(axis=0) + bounds), axis=1)
    extra, centres = extra[near], centres[near]
    if not extra.size:
        return own
    # heights shrunk so that the ball of radius reach spans the taller search vertically
    squash = np.array([1.0, 1.0, reach / bounds[2]])
    dist, nearest = cKDTree(head_centres * squash).query(centres * squash, distance_upper_bound=reach + _EPS)
    ok = np.isfinite(dist)
    owner = owner_of[nearest[ok]]
    extra = extra[ok]
    return [np.concatenate([cells, extra[owner == k]]) for k, cells in enumerate(own)]


def _cluster_candidates(k, cells, log_odds, points, cache, settings):
    """Up to ``per_cluster`` refined maxima ``(score, point (3,), k)`` among ``cells``, best first."""
    if cells.size > settings.max_cells:
        cells = cells[np.argsort(-log_odds[cells], kind='stable')[:settings.max_cells]]
    pts, e = cache.energy([(points.cell_key, int(i)) for i in cells], points.cells)
    n_sub = len(points.sub)
    out = []
    for _ in range(int(settings.per_cluster)):
        b = int(np.argmax(e))
        if not np.isfinite(e[b]):
            break
        q, eq = cache.energy([(points.fine_key, int(cells[b // n_sub]), b % n_sub)], points.cubes)
        j = int(np.argmax(eq))
        out.append((float(eq[j]), q[j], k))
        e[np.linalg.norm(pts - pts[b], axis=1) < settings.separation] = -np.inf
    return out


def _placed(head, candidates, separation, alternative_fraction):
    """
    Each cluster of ``head`` at its best candidate, with ``score`` and ``margin``, best score first.

    A cluster's other candidates farther than ``separation`` from its best and scoring at least
    ``alternative_fraction`` of the best score of all are further entries with the cluster's cells (e.g.
    a source and its mirror image inside one cluster, which the data cannot tell apart: both are
    reported, each margin small).
    """
    scores = np.array([x[0] for x in candidates])
    points = np.array([x[1] for x in candidates])
    owner = np.array([x[2] for x in candidates])
    listable = alternative_fraction * scores.max()
    out = []
    for k, c in enumerate(head):
        mine = np.flatnonzero(owner == k)
        best = mine[np.argmax(scores[mine])]
        listed = [best] + [j for j in mine[np.argsort(-scores[mine], kind='stable')]
                           if j != best and scores[j] >= listable
                           and np.linalg.norm(points[j] - points[best]) > separation]
        for j in listed:
            far = np.linalg.norm(points - points[j], axis=1) > separation
            rival = float(scores[far].max()) if far.any() else 0.0
            out.append(replace(c, centroid=points[j].copy(), weighted_centroid=c.centroid,
                               score=float(scores[j]), margin=float(scores[j]) - rival))
    out.sort(key=lambda x: -x.score)
    return out


def refine_sources(grid: GridSpec, log_odds, clusters, floor: FloorReflection,
                   settings: RefinementSettings = RefinementSettings(),
                   cache: Optional[EnergyCache] = None) -> List[SourceCluster]:
    """
    Locate each cluster's source to sub-cell precision and rank the clusters (module docstring).

    Parameters
    ----------
    grid : GridSpec
    log_odds : ndarray (n_cells,)
        The evidence the clusters were extracted from.
    clusters : list[SourceCluster]
        From ``extract_sources``.
    floor : FloorReflection
        The summed per-geometry GCC-PHAT tables of the packets behind ``log_odds``.
    settings : RefinementSettings
        Subdivisions, separation, work bounds, local search and image weight.
    cache : EnergyCache or None
        Keeps the energies of the points scored in the last call, so that a call after one more packet
        reads only the geometries that changed (the fusion node's case); same results to rounding.  Its
        ``image_weight`` must be ``settings.cache_weight``, and it must serve one grid only.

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
    if cache is None:
        cache = EnergyCache(settings.cache_weight)
    elif cache.image_weight != settings.cache_weight:
        raise ValueError(f'the cache holds energies for image_weight {cache.image_weight}, '
                         f'refine_sources was asked for {settings.image_weight}')
    cache.start(floor)
    points = _CandidatePoints(grid, settings)
    head, tail = clusters[:settings.max_clusters], clusters[settings.max_clusters:]
    candidates = []      # (score, point (3,), cluster index)
    for k, cells in enumerate(_search_cells(grid, lo, head, settings, floor.microphone_height_span())):
        candidates += _cluster_candidates(k, cells, lo, points, cache, settings)
    placed = _placed(head, candidates, settings.separation, settings.alternative_fraction)
    if settings.delay_fit and placed:
        placed = _fitted(placed, floor, settings, [axis for axis in range(3) if grid.shape[axis] == 1])
    return placed + tail


def _fitted(placed, floor, settings, held_axes):
    """
    Return ``placed`` (best first) with the entries that may be the source at their fitted positions.

    Those are the entries scoring ``alternative_fraction`` of the best; the others, and those the fit is
    not used for, are unchanged.
    """
    # only the entries that may be the source: a fit costs about 10 ms on a driving robot's 64 geometries
    listable = [i for i, c in enumerate(placed) if c.score >= settings.alternative_fraction * placed[0].score]
    fits = fit_positions(floor.groups, [placed[i].centroid for i in listable], settings.fit_window,
                         settings.fit_delay_sigma, settings.fit_max_shift, floor.floor_height,
                         floor.speed_of_sound, floor.image_separation, settings.image_weight, held_axes)
    out = list(placed)
    for i, fit in zip(listable, fits):
        if fit.used:
            out[i] = replace(out[i], centroid=fit.position)
    return out
