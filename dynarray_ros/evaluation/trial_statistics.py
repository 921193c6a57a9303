# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Statistics of the experiments: the acceptance threshold on ``L_c``, Figure 5's curves, Table 1."""

import math

import numpy as np

from dynarray_ros.evaluation.experiments import VARIANTS
from dynarray_ros.evaluation.hand_trials import COMBINATION_SIZES

POSITIVE_RADIUS = 0.2       # m: the paper's 8 inches, the speaker's height
ACCEPTANCE = 0.8            # Table 1: the threshold accepting 80 % of the estimates


def acceptance_threshold(log_likelihoods, fraction=ACCEPTANCE):
    """
    Return the largest ``L_c`` threshold accepting at least ``fraction`` of the estimates (L >= it).

    Parameters
    ----------
    log_likelihoods : array_like (n,)
        ``L_c`` of every estimate.
    fraction : float
        In (0, 1].

    """
    L = np.sort(np.asarray(log_likelihoods, float))[::-1]
    if L.size == 0:
        return math.nan
    k = max(1, int(math.ceil(float(fraction) * L.size - 1e-9)))
    return float(L[k - 1])


def threshold_curves(log_likelihoods, errors, thresholds, radius=POSITIVE_RADIUS):
    """
    Figure 5's curves over ``thresholds`` (m,).

    Returns dict of arrays (m,): 'accepted' (fraction of estimates with L >= threshold), 'mean_error'
    (m, over the accepted; NaN when none), 'positive' and 'negative' (fractions of all estimates that
    are accepted and within / beyond ``radius`` m of the truth: the paper's ROC axes).
    """
    L = np.asarray(log_likelihoods, float)
    e = np.asarray(errors, float)
    n = max(L.size, 1)
    out = {k: [] for k in ('accepted', 'mean_error', 'positive', 'negative')}
    for t in thresholds:
        acc = L >= t
        out['accepted'].append(acc.sum() / n)
        out['mean_error'].append(float(e[acc].mean()) if acc.any() else math.nan)
        out['positive'].append(np.sum(acc & (e <= radius)) / n)
        out['negative'].append(np.sum(acc & (e > radius)) / n)
    return {k: np.array(v, float) for k, v in out.items()}


def summarize_hand(results, variants=VARIANTS, sizes=COMBINATION_SIZES, fraction=ACCEPTANCE):
    """
    Table 1 rows from experiment-A results (list of HandTrialResult).

    Returns list of dict: variant, positions, grids, threshold (L_c accepting ``fraction``), accepted,
    mean_3d / mean_2d (m, 3D grid, 3D and horizontal error at that threshold), mean_plane (m, the 2D
    grid at the source height, at its own 80 % threshold ``threshold_plane``), mean_3d_all / mean_2d_all
    / mean_plane_all (m, every estimate), median_3d_all, within_0.2 (fraction of all 3D estimates within
    0.2 m); with the ambiguity margin (``CombinationResult.margin``) as the acceptance statistic
    instead of ``L_c``: threshold_margin, mean_3d_margin, mean_2d_margin (m); the paper's estimate (the
    unrefined weighted centroid, ranked by ``L_c``) at the same ``L_c`` threshold: mean_3d_centroid,
    mean_2d_centroid (m).
    """
    rows = []
    combos = [c for r in results for c in r.combinations]
    for v in variants:
        for size in sizes:
            cs = [c for c in combos if c.variant == v and c.n_positions == size]
            if not cs:
                continue
            L = np.array([c.log_likelihood for c in cs])
            e3 = np.array([c.error_3d for c in cs])
            e2 = np.array([c.error_2d for c in cs])
            thr = acceptance_threshold(L, fraction)
            acc = L >= thr
            M = np.array([c.margin if math.isfinite(c.margin) else -math.inf for c in cs])
            thr_m = acceptance_threshold(M, fraction)
            acc_m = M >= thr_m
            e3c = np.array([c.error_3d_centroid for c in cs])
            e2c = np.array([c.error_2d_centroid for c in cs])
            Lp = np.array([c.log_likelihood_plane for c in cs])
            ep = np.array([c.error_plane for c in cs])
            thr_p = acceptance_threshold(Lp, fraction)
            acc_p = Lp >= thr_p
            rows.append({'variant': v, 'positions': size, 'grids': len(cs), 'threshold': thr,
                         'accepted': float(acc.mean()), 'mean_3d': float(e3[acc].mean()),
                         'mean_2d': float(e2[acc].mean()), 'mean_plane': float(ep[acc_p].mean()),
                         'threshold_plane': thr_p, 'mean_plane_all': float(ep.mean()),
                         'mean_3d_all': float(e3.mean()),
                         'mean_2d_all': float(e2.mean()), 'median_3d_all': float(np.median(e3)),
                         'within_0.2': float(np.mean(e3 <= POSITIVE_RADIUS)),
                         'threshold_margin': thr_m, 'mean_3d_margin': float(e3[acc_m].mean()),
                         'mean_2d_margin': float(e2[acc_m].mean()),
                         'mean_3d_centroid': float(e3c[acc].mean()),
                         'mean_2d_centroid': float(e2c[acc].mean())})
    return rows


def summarize_discovery(results, configurations=('known', 'camera', 'robot_only')):
    """
    Experiment-B rows from a list of DiscoveryTrialResult.

    Returns list of dict: configuration, trials, mean_3d, median_3d, max_3d, mean_2d (m).
    """
    rows = []
    for v in configurations:
        e = np.array([r.errors[v][0] for r in results if v in r.errors])
        e2 = np.array([r.errors[v][1] for r in results if v in r.errors])
        if e.size == 0:
            continue
        rows.append({'configuration': v, 'trials': int(e.size), 'mean_3d': float(e.mean()),
                     'median_3d': float(np.median(e)), 'max_3d': float(e.max()), 'mean_2d': float(e2.mean())})
    return rows
