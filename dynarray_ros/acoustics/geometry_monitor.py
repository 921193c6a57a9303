# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What the microphones in use can resolve, re-judged when they change: the verdicts a fusion node reports.

The geometry (``acoustics.array_geometry``) is analysed again when the set of microphones in use with
known positions changes or one of them moved more than ``move_m``; a verdict (the set, rank, coincident
pairs, microphones outside the grid) is *new* when it differs from the last one, which is when a node logs
and counts it.
"""

from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple

import numpy as np

from dynarray_ros.acoustics.array_geometry import analyze_geometry

#: metres a microphone in use may move before its geometry is analysed again
GEOMETRY_MOVE = 0.1
#: the log level :meth:`GeometryMonitor.update` gives a failed analysis (a warning worth throttling)
FAILED = 'failed'


@dataclass(frozen=True)
class GeometryCheck:
    """
    The outcome of one analysis.

    Attributes
    ----------
    in_use : tuple of str
        The microphones in use with known positions, sorted.
    text : str
        One line on what they resolve (or why the analysis failed, with ``error``).
    warn : bool
        The verdict is a warning (fewer than two microphones, or the analysis warned).
    rank : int or None
        Rank of the geometry (None with fewer than two microphones or on error).
    new : bool
        The verdict differs from the last one reported.
    counts : dict
        Diagnostics counter -> amount to add when the verdict is new (outside the grid, coincident pairs).
    error : bool
        The analysis refused the positions (``text`` says why); nothing was remembered.

    """

    in_use: Tuple[str, ...]
    text: str
    warn: bool = False
    rank: Optional[int] = None
    new: bool = False
    counts: Dict[str, int] = field(default_factory=dict)
    error: bool = False


class GeometryMonitor:
    """
    Re-analyses the geometry of the microphones in use when they change (module docstring).

    Parameters
    ----------
    grid : core.spatial_grid.GridSpec
        The evidence grid (microphones outside it are reported).
    min_separation : float
        Pairs closer than this (m) are reported as coincident.
    move_m : float
        Movement (m) of a microphone in use that triggers a new analysis.

    """

    def __init__(self, grid, min_separation: float, move_m: float = GEOMETRY_MOVE):
        self.grid = grid
        self.min_separation = float(min_separation)
        self.move_m = float(move_m)
        self._last_set = None   # (names, positions (n, 3)) of the last analysis
        self._last_verdict = None

    def check(self, names, known) -> Optional[GeometryCheck]:
        """
        Judge the microphones of a packet: ``names`` (its channels), ``known`` name -> KnownMicrophone.

        Returns None when neither the set nor a position changed enough since the last analysis.
        """
        in_use = tuple(sorted(n for n in names if n in known))
        positions = np.array([known[n].position for n in in_use], dtype=float).reshape(-1, 3)
        last = self._last_set
        if (last is not None and last[0] == in_use
                and np.all(np.linalg.norm(positions - last[1], axis=1) <= self.move_m)):
            return None
        counts, rank = {}, None
        if len(in_use) < 2:
            verdict = (in_use,)
            text = (f'{len(in_use)} microphone{"" if len(in_use) == 1 else "s"} with known positions '
                    f'({", ".join(in_use) or "none"}): nothing is resolvable, packets are not used')
            warn = True
        else:
            try:
                report = analyze_geometry(positions, in_use, grid=self.grid,
                                          min_separation=self.min_separation)
            except ValueError as exc:
                return GeometryCheck(in_use, f'microphone geometry not analysed: {exc}', error=True)
            pairs = tuple(report.degenerate_pairs and [(a, b) for a, b, _ in report.degenerate_pairs])
            verdict = (in_use, report.rank, pairs, tuple(report.outside_grid))
            text, warn, rank = report.summary(), bool(report.warnings), report.rank
            if report.outside_grid:
                counts['microphones outside the grid'] = len(report.outside_grid)
            if report.degenerate_pairs:
                counts['coincident microphone pairs'] = len(report.degenerate_pairs)
        self._last_set = (in_use, positions)
        new = verdict != self._last_verdict
        self._last_verdict = verdict
        return GeometryCheck(in_use, text, warn, rank, new, counts if new else {})

    def update(self, names, known, diag) -> Optional[Tuple[str, str]]:
        """
        Run :meth:`check` and put the verdict in ``diag`` (a ``core.diagnostics.Diagnostics``).

        Returns what to log, ``(level, line)``, or None: a new verdict is logged ('warning' or 'info') and
        counted; a failed analysis is ``(FAILED, reason)``, a warning that repeats while the positions do.
        """
        check = self.check(names, known)
        if check is None:
            return None
        if check.error:
            return FAILED, check.text
        if check.rank is not None:
            diag.set_value('geometry rank', check.rank)
        diag.set_value('geometry', check.text)
        if not check.new:
            return None
        diag.count('geometry reports')
        for key, n in check.counts.items():
            diag.count(key, n)
        if check.warn:
            diag.count('geometry warnings')
        return ('warning' if check.warn else 'info',
                f'microphones in use: {", ".join(check.in_use) or "none"}: {check.text}')
