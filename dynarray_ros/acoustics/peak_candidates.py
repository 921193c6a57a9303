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
was reported). So the highest local maxima of the log-odds at or above a lower fraction of the peak
that the refinement's search around the clusters does not reach are offered to the refinement as
one-cell clusters; the refinement's score decides, and a candidate is reported only when it scores at
least ``alternative_fraction`` of the best.
"""

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from dynarray_ros.acoustics.source_extraction import extract_sources
from dynarray_ros.core.spatial_grid import GridSpec

#: candidates stay at least this many cells apart whatever ``reach`` (each must be its own component)
MIN_APART_CELLS = 2.0
# the 26-neighbourhood of a cell (8 in a single z layer: the filter's z extent of 3 clips to the one layer)
_NEIGHBOURHOOD = (3, 3, 3)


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
    shaped = lo.reshape(grid.shape)
    is_max = (shaped == ndimage.maximum_filter(shaped, size=_NEIGHBOURHOOD, mode='nearest')).ravel()
    cells = np.flatnonzero(is_max & (lo >= fraction * peak))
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
        if all(np.linalg.norm(centre - q) > apart for q in grid.centers_of(np.array(chosen, dtype=np.intp))):
            chosen.append(int(cell))
            if len(chosen) == limit:
                break
    if not chosen:
        return []
    only = np.zeros_like(lo)
    only[chosen] = lo[chosen]
    # the chosen cells are > reach apart, so each is its own one-cell component of ``only``
    return extract_sources(grid, only, fraction=min(1.0, float(lo[chosen].min()) / float(lo[chosen].max())))
