# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Peak candidates: local maxima of the evidence below the extraction's cut, scored by the refinement too.

Why: the log-odds of a cell count how often packets put the source there, the refinement's direct +
floor-image energy how strongly all packets together do. Where the physics differs from the model (a
speed of sound 1.5 % off, cardioid microphones facing away, a far source at 0 dB SNR) the packets'
individual maxima scatter and the log-odds at the source can fall to 0.6-0.8 of a ridge elsewhere, below
the extraction's ``cluster_fraction`` (0.9) and beyond the refinement's ``search_reach`` (0.3 m) of every
cluster, while its summed energy is still the highest of the grid (``bench/model_mismatch.py``, seed 7 at
c - 1.5 %: energy 2.15 at the source, log-odds 0.76 of the peak, against 1.87 at the 1.2 m-off ridge that
was reported; the search's height, ``refinement.search_height``, now reaches the source there, 1.2 m below
the reported lobe). So the highest local maxima of the log-odds at or above a lower fraction of the peak
that the refinement's search around the clusters does not reach are offered to the refinement as
one-cell clusters; the refinement's score decides, and a candidate is reported only when it scores at
least ``alternative_fraction`` of the best (``SourceLocalizer`` then refines the clusters once more with
the reported candidates only, so that a candidate that does not compete lowers no cluster's margin).
"""

import numpy as np
from scipy.spatial import cKDTree

from dynarray_ros.acoustics.source_extraction import CELL_VARIANCE_PER_EDGE2, SourceCluster
from dynarray_ros.core.spatial_grid import GridSpec

#: candidates stay at least this many cells apart whatever ``reach`` (each must be its own component)
MIN_APART_CELLS = 2.0


def peak_candidates(grid: GridSpec, log_odds, clusters, fraction, reach, limit, searched=1.0):
    """
    One-cell clusters (list[SourceCluster], highest log-odds first) at local maxima of ``log_odds``.

    Parameters
    ----------
    grid : GridSpec
    log_odds : ndarray (n_cells,)
        The evidence ``clusters`` were extracted from.
    clusters : list[SourceCluster]
        The extracted clusters: a maximum within ``reach`` (m) of one of their cells and at or above
        ``searched`` of the peak is left out (the refinement's search around a cluster covers it already),
        so is any within ``MIN_APART_CELLS`` cells of them.
    fraction : float
        In (0, 1]: only maxima at or above ``fraction`` of the peak log-odds.
    reach : float
        m; also the least distance between two candidates (the higher is kept; at least
        ``MIN_APART_CELLS`` cells).
    limit : int
        At most this many candidates (0: none).
    searched : float
        The refinement's ``search_fraction`` (1: only the clusters' own cells are searched).

    Returns ``[]`` when the peak log-odds is <= 0 (nothing to extract).

    """
    lo = np.asarray(log_odds, dtype=float)
    peak = float(lo.max()) if lo.size else 0.0
    if limit <= 0 or peak <= 0.0:
        return []
    cells = _local_maxima(grid, lo, np.flatnonzero(lo >= fraction * peak))
    cells = cells[np.argsort(-lo[cells], kind='stable')]
    apart = max(float(reach), MIN_APART_CELLS * grid.resolution)
    centres = grid.centers_of(cells)
    if clusters and len(cells):
        own = grid.centers_of(np.concatenate([c.cell_indices for c in clusters]))
        dist = cKDTree(own).query(centres, distance_upper_bound=apart)[0]
        unsearched = (lo[cells] < searched * peak) & (dist > MIN_APART_CELLS * grid.resolution)
        keep = (dist > apart) | unsearched
        cells, centres = cells[keep], centres[keep]
    chosen = []
    for cell, centre in zip(cells, centres):
        if all(np.linalg.norm(centre - q) > apart for _, q in chosen):
            chosen.append((int(cell), centre))
            if len(chosen) == limit:
                break
    return [_one_cell(grid, lo, cell, centre) for cell, centre in chosen]


def _local_maxima(grid, lo, cells):
    """Return the ``cells`` (flat indices) whose log-odds are >= their 26 neighbours' (edges repeated)."""
    shaped = lo.reshape(grid.shape)
    padded = np.pad(shaped, 1, mode='edge')
    i, j, k = np.unravel_index(cells, grid.shape)
    value = shaped[i, j, k]
    is_max = np.ones(len(cells), dtype=bool)
    for di, dj, dk in np.ndindex(3, 3, 3):
        if (di, dj, dk) != (1, 1, 1):
            is_max &= value >= padded[i + di, j + dj, k + dk]
    return cells[is_max]


def _one_cell(grid, lo, cell, centre):
    """Return the ``SourceCluster`` of one cell as ``extract_sources`` builds it (covariance: the cell's)."""
    value = float(lo[cell])
    return SourceCluster(centroid=centre.copy(), log_likelihood=value, n_cells=1,
                         peak_probability=float(0.5 * (1.0 + np.tanh(0.5 * value))),
                         cell_indices=np.array([cell], dtype=np.intp),
                         spread=np.eye(3) * (CELL_VARIANCE_PER_EDGE2 * grid.resolution ** 2),
                         posterior_mean=centre.copy())
