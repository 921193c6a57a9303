# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Source extraction: clusters of high evidence in a log-odds grid, ranked as source hypotheses.

Cells whose log-odds are below ``fraction`` (0.9) of the grid's maximum are discarded; the rest are
grouped into connected components (26-connectivity in 3D, 8 in a single z layer).  Each cluster
``c`` gets its combined log-likelihood ``L_c`` (the sum of its cells' log-odds) and its centroid
``mu_c`` weighted by the log-odds.  Clusters are returned by decreasing ``L_c``: the first is the
most likely source, the others candidate further sources.

When the maximum log-odds is <= 0 no cell holds more evidence for a source than the 0.5 prior (an
empty grid, or only negative evidence): nothing is extracted, so ``[]`` is returned rather than a
cluster of "least unlikely" cells.

Position covariance of a cluster (``SourceCluster.covariance``, m^2): with one source in the cluster and
independent cells, the probability that the source is in cell ``i`` and in no other is proportional to the
cell's odds, so the posterior of the source's cell over the cluster is ``p_i ~ exp(l_i)`` (``l_i`` its
log-odds). Each cell is a uniform cube of edge ``r`` (the grid resolution), so the posterior's second
moment about the reported position ``x`` is ``sum_i p_i (c_i - x)(c_i - x)^T + (r^2 / 12) I`` (``c_i`` the
cell centres): ``spread`` (the moment about the posterior mean ``m = sum_i p_i c_i``, cell variance
included) plus ``(m - x)(m - x)^T``. The cell term applies on every axis, in a one-layer grid too (the
layer is one cell thick). A cluster whose evidence peaks in one cell has about ``(r^2 / 12) I``. It is
conservative: its trace was 2.7-4.4 times the mean squared error of repeated free-field scenes
(``test/acoustics/test_source_covariance.py``) and 2.4-44 times on reverberant ones
(``bench/source_covariance.py``), where the sub-cell refinement places the source well inside its cluster.
"""

from dataclasses import dataclass
import math
from typing import ClassVar, Optional

import numpy as np
from scipy import ndimage

from dynarray_ros.core.spatial_grid import GridSpec
from dynarray_ros.core.tunables import check_settings, OPEN_MARGIN, tunable

_STRUCTURE_26 = np.ones((3, 3, 3), dtype=bool)
#: variance of a uniform position across a cell of unit edge, per axis: a cell of edge r adds r^2 / 12
CELL_VARIANCE_PER_EDGE2 = 1.0 / 12.0


@dataclass(frozen=True)
class ExtractionSettings:
    """Tunables of source extraction (array file section ``tuning.extraction``)."""

    SECTION: ClassVar[str] = 'extraction'
    cluster_fraction: float = tunable(0.9, 'cells below this fraction of the maximum log-odds are discarded '
                                           'before clustering', lo=OPEN_MARGIN, hi=1)
    min_log_likelihood: float = tunable(0.0, "clusters whose L_c is below this are left out (0 keeps "
                                             "every cluster: a cluster's L_c is always positive)",
                                        lo=0, hi=1e12)
    every_packet: bool = tunable(True, 'SourceLocalizer.process_packet extracts the sources after every used '
                                       'packet (else on request); the fusion node extracts by period')
    period: float = tunable(0.15, 'fusion node: wall time between two extractions, at most one per period '
                                  'and at the latest one period after the newest used packet (0: after '
                                  'every used packet, as a replay needs for one source per packet)', 's',
                            lo=0, hi=3600)
    identity_gate: float = tunable(3.0, 'Mahalanobis gate within which a source keeps the id of one of the '
                                        'previous extraction (acoustics.source_identity)', 'sigmas',
                                   lo=OPEN_MARGIN, hi=100)
    identity_keep: int = tunable(10, 'extractions a source that is not extracted keeps its id',
                                 'extractions', lo=0, hi=100000)

    def __post_init__(self):
        """Check every field against its declaration (the fields have no relations to check)."""
        check_settings(self)


@dataclass(frozen=True, eq=False)
class SourceCluster:
    """
    One source hypothesis.

    Attributes
    ----------
    centroid : ndarray (3,)
        The cluster's position estimate in metres (world frame): its log-odds-weighted centroid, or,
        after ``source_refinement.refine_sources``, the sub-cell point of the cluster with the largest
        direct + floor-image GCC-PHAT energy.
    log_likelihood : float
        ``L_c``, sum of the cluster's log-odds.
    n_cells : int
        Cells in the cluster.
    peak_probability : float
        Largest occupancy probability in the cluster.
    cell_indices : ndarray (n_cells,) int
        Flat grid indices of the cluster's cells.
    weighted_centroid : ndarray (3,) or None
        The log-odds-weighted centroid when ``centroid`` was refined (None: ``centroid`` is it).
    score : float
        Refinement only (else NaN): direct + floor-image GCC-PHAT energy at ``centroid``, summed over
        the packets and pairs (each packet's pair weights sum to 1).
    margin : float
        Refinement only (else NaN): ``score`` minus the best score of any candidate point farther than
        the refinement's ``separation`` from ``centroid`` (another cluster, or a second intersection
        inside this one); the first cluster's is >= 0, a log-likelihood ratio (see
        ``source_refinement.refine_sources``).
    spread : ndarray (3, 3) or None
        Second moment of the posterior of the source's cell about ``posterior_mean``, cell variance
        included, m^2 (module docstring; None for a cluster built without it).
    posterior_mean : ndarray (3,) or None
        Mean of that posterior, m (world frame).
    level : float
        With the refinement (else NaN): the source's level at ``centroid``, the mean square of its direct
        sound at 1 m in the band, full scale 1 (``acoustics.source_level``).

    """

    centroid: np.ndarray
    log_likelihood: float
    n_cells: int
    peak_probability: float
    cell_indices: np.ndarray
    weighted_centroid: Optional[np.ndarray] = None
    score: float = math.nan
    margin: float = math.nan
    spread: Optional[np.ndarray] = None
    posterior_mean: Optional[np.ndarray] = None
    level: float = math.nan

    @property
    def relative_margin(self) -> float:
        """``margin / score`` (``relative_margin``; NaN unless refined)."""
        return relative_margin(self.margin, self.score)

    @property
    def covariance(self) -> Optional[np.ndarray]:
        """
        The position covariance, m^2 (3, 3), about ``centroid`` (module docstring); None without ``spread``.

        ``spread`` plus the outer product of the offset from ``posterior_mean`` to ``centroid``.
        """
        if self.spread is None or self.posterior_mean is None:
            return None
        d = np.asarray(self.centroid, dtype=float) - self.posterior_mean
        return self.spread + np.outer(d, d)


def relative_margin(margin, score) -> float:
    """
    ``margin / score`` of a refined entry: the share of its energy by which it beats its best rival.

    NaN when either is NaN or ``score`` is not positive (nothing vouches for the entry). Small values mark
    the estimates to doubt (``bench/model_mismatch.py``: below 0.1 for 17 of the 19 one-source estimates
    off by more than 0.5 m over its 60 scenes with the wireless microphones, for 91 of the 690 within 0.1 m).
    """
    margin, score = float(margin), float(score)
    return margin / score if score > 0.0 else math.nan


def _posteriors(lab, w, centers, peak_lo, n, resolution):
    """
    Per-cluster posterior of the source's cell, ``p ~ exp(log-odds)``: means (n, 3) m, moments (n, 3, 3) m^2.

    ``lab`` (k,) cluster of each cell, ``w`` (k,) its log-odds, ``centers`` (k, 3); the moments are taken
    about the means and include the cell variance ``r^2 / 12`` on each axis.
    """
    p = np.exp(w - peak_lo[lab])  # <= 1: the cluster's peak cell has weight 1, no overflow
    total = np.bincount(lab, weights=p, minlength=n)
    mean = np.stack([np.bincount(lab, weights=p * centers[:, i], minlength=n) for i in range(3)], axis=1)
    mean /= total[:, None]
    d = centers - mean[lab]
    moments = np.empty((n, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            moments[:, i, j] = moments[:, j, i] = np.bincount(lab, weights=p * d[:, i] * d[:, j], minlength=n)
    moments /= total[:, None, None]
    return mean, moments + np.eye(3) * (CELL_VARIANCE_PER_EDGE2 * resolution ** 2)


def extract_sources(grid: GridSpec, log_odds, fraction=0.9, min_log_likelihood=None):
    """
    Ranked clusters (list[SourceCluster], ``log_likelihood`` descending) of a log-odds grid.

    Parameters
    ----------
    grid : GridSpec
        The grid of ``log_odds``.
    log_odds : ndarray (n_cells,)
        Evidence per cell.
    fraction : float
        In (0, 1]: cells below ``fraction * max`` are discarded.
    min_log_likelihood : float or None
        Acceptance threshold: clusters with ``L_c`` below it are left out (None keeps all).

    """
    lo = np.asarray(log_odds, dtype=float)
    if lo.shape != (grid.n_cells,):
        raise ValueError(f'log_odds must have shape ({grid.n_cells},), got {lo.shape}')
    if not np.all(np.isfinite(lo)):
        raise ValueError('log_odds contains NaN or Inf')
    fraction = float(fraction)
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f'fraction must be in (0, 1], got {fraction}')
    peak = float(lo.max())
    if peak <= 0.0:
        return []
    keep = lo >= fraction * peak
    labels, n = ndimage.label(keep.reshape(grid.shape), structure=_STRUCTURE_26)
    labels = labels.ravel()
    cells = np.flatnonzero(labels)
    lab = labels[cells] - 1
    w = lo[cells]
    centers = grid.centers_of(cells)
    total = np.bincount(lab, weights=w, minlength=n)
    counts = np.bincount(lab, minlength=n)
    centroid = np.stack([np.bincount(lab, weights=w * centers[:, i], minlength=n) for i in range(3)], axis=1)
    centroid /= total[:, None]
    peak_lo = np.full(n, -np.inf)
    np.maximum.at(peak_lo, lab, w)
    means, spreads = _posteriors(lab, w, centers, peak_lo, n, grid.resolution)
    order = np.argsort(lab, kind='stable')
    split = np.split(cells[order], np.cumsum(counts)[:-1])
    out = []
    for c in np.argsort(-total, kind='stable'):
        if min_log_likelihood is not None and total[c] < min_log_likelihood:
            continue
        out.append(SourceCluster(centroid=centroid[c], log_likelihood=float(total[c]), n_cells=int(counts[c]),
                                 peak_probability=float(0.5 * (1.0 + np.tanh(0.5 * peak_lo[c]))),
                                 cell_indices=split[c], spread=spreads[c],
                                 posterior_mean=means[c]))
    return out
