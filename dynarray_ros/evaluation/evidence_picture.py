# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A picture of an evidence grid: top (x-y) and side (x-z) maximum projections, as a PNG.

The colour is each cell's log-odds relative to the grid's maximum (clipped to [0, 1]): after many updates
the probabilities of a whole region saturate at 1, the log-odds keep their contrast. The microphones, the
robot's path (or each team robot's), the true source and the estimate are drawn on both views.
matplotlib is imported only when a picture is drawn (with the non-interactive Agg backend).
"""

from pathlib import Path

import numpy as np

# figure size (inches) and resolution (dots per inch): two square-ish panels and a colour bar
FIGURE_SIZE_IN = (12, 5.2)
FIGURE_DPI = 110
# the two panels: (axis index across, axis index up, title, label of the vertical axis), max over the third
VIEWS = (((0, 1), 2, 'top view (max over z)', 'y (m)'),
         ((0, 2), 1, 'side view (max over y)', 'z (m)'))
# colours of the robot paths, in turn (the first: the single robot's)
PATH_COLOURS = ['deepskyblue', 'orange', 'springgreen', 'violet', 'gold', 'tomato']


def evidence_from_cells(grid, points, values) -> np.ndarray:
    """
    Per-cell evidence (n_cells,) from cell centres ``points`` (n, 3) m with ``values`` (n,).

    Cells not listed (e.g. below a display threshold) get 0 (no evidence); points outside ``grid`` are
    ignored.
    """
    out = np.zeros(grid.n_cells)
    idx = grid.index_of(np.asarray(points, dtype=float))
    ok = idx >= 0
    out[idx[ok]] = np.asarray(values, dtype=float)[ok]
    return out


def relative_evidence(grid, log_odds) -> np.ndarray:
    """Log-odds (n_cells,) over their maximum, clipped to [0, 1], as a volume of ``grid.shape``."""
    lo = np.asarray(log_odds, dtype=float)
    peak = float(lo.max())
    return (np.clip(lo / peak, 0.0, 1.0) if peak > 0 else np.zeros_like(lo)).reshape(grid.shape)


def save_evidence_picture(path, grid, log_odds, truth=None, estimate=None, microphones=None,
                          robot_path=None, title=''):
    """
    Save the top and side maximum projections of an evidence grid as a PNG (see the module docstring).

    Parameters
    ----------
    path : str or Path
        Output file (its folder is created).
    grid : GridSpec
        The grid of ``log_odds``.
    log_odds : ndarray (n_cells,)
        Evidence per cell (C order over x, y, z).
    truth, estimate : array_like (3,), optional
        True and estimated source positions, m.
    microphones : dict[str, array_like (3,)], optional
        Microphone positions to mark (e.g. the wireless ones), m.
    robot_path : array_like (n, 2 or 3) or dict[str, array_like], optional
        Robot base positions over the run, m; a team's: robot name -> its path (one colour each).
    title : str
        Figure title.

    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    vol = relative_evidence(grid, log_odds)
    lo, hi = np.asarray(grid.min, dtype=float), np.asarray(grid.max, dtype=float)
    paths = robot_path if isinstance(robot_path, dict) else {'robot path': robot_path}
    rp = {name: p for name, p in ((n, _path_3d(p)) for n, p in paths.items()) if p is not None}
    fig, axes = plt.subplots(1, 2, figsize=FIGURE_SIZE_IN, gridspec_kw={'width_ratios': [1, 1]})
    for ax, ((a, b), hidden, name, ylabel) in zip(axes, VIEWS):
        im = ax.imshow(vol.max(axis=hidden).T, origin='lower', extent=(lo[a], hi[a], lo[b], hi[b]),
                       cmap='magma', vmin=0.0, vmax=1.0, aspect='equal', interpolation='nearest')
        _draw_marks(ax, a, b, truth, estimate, microphones, rp)
        ax.set_xlabel('x (m)')
        ax.set_ylabel(ylabel)
        ax.set_title(name)
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
    axes[0].legend(loc='lower left', fontsize=7, framealpha=0.6)
    fig.colorbar(im, ax=axes, shrink=0.8, label='evidence (log-odds / maximum)')
    if title:
        fig.suptitle(title)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)


def _path_3d(robot_path):
    """Return the robot path as (n, 3) m (a 2-D path on the floor, z = 0), or None when empty."""
    if robot_path is None or not len(robot_path):
        return None
    rp = np.asarray(robot_path, dtype=float)
    return np.column_stack([rp, np.zeros(len(rp))]) if rp.shape[1] == 2 else rp


def _draw_marks(ax, a, b, truth, estimate, microphones, robot_path):
    """Draw the paths (dict name -> (n, 3)), microphones, truth, estimate on one panel (axes ``a``, ``b``)."""
    for (name, path), colour in zip(robot_path.items(), PATH_COLOURS * len(robot_path)):
        ax.plot(path[:, a], path[:, b], '-', color=colour, lw=1.2, label=name)
    for i, (n, p) in enumerate(sorted((microphones or {}).items())):
        p = np.asarray(p, dtype=float)
        ax.plot(p[a], p[b], '^', color='lime', ms=8, mec='k', label='microphones' if i == 0 else None)
        ax.annotate(n, (p[a], p[b]), textcoords='offset points', xytext=(4, 4), color='lime', fontsize=7)
    if truth is not None:
        ax.plot(truth[a], truth[b], '*', color='white', ms=14, mec='k', label='true source')
    if estimate is not None:
        ax.plot(estimate[a], estimate[b], 'x', color='cyan', ms=11, mew=2.5, label='estimate')
