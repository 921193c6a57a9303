# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What a set of microphone positions can and cannot resolve.

Time differences of arrival only depend on the distances from a source to the microphones, so any
motion of the source that keeps all those distances fixed is invisible:

- two microphones at the same place (closer than ``min_separation``) form a degenerate pair with no delay
  information at all;
- microphones on one line (rank 1): every rotation about that line keeps the distances, so only the
  distance along the line and from it are seen - in the far field only the angle from the axis, a cone;
- microphones in one plane (rank 2): the mirror image across the plane keeps the distances, so a source
  and its reflection through the plane cannot be told apart (which half-space it is in is unknown);
- three or more non-coplanar microphones (rank 3) resolve 3D positions (given enough pairs and SNR).

A dynamic array changes with time (the robot moves, microphones appear and leave); the fusion node
reports this analysis whenever its set of microphones changes.  Positions in metres, shape (n, 3).
"""

from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from dynarray_ros.acoustics.stream_inclusion import DEFAULT_MIN_SEPARATION
from dynarray_ros.core.spatial_grid import GridSpec

#: default distance (m) within which microphones count as on a line / in a plane
DEFAULT_FLAT_TOLERANCE = 0.01
# grid cells sampled when checking whether a mirror ambiguity falls inside the grid
_MIRROR_SAMPLE = 4096


@dataclass
class GeometryReport:
    """
    Resolvability of a microphone set.

    Attributes
    ----------
    names : list[str]
        Microphones analysed.
    rank : int
        Dimension of the span of the (distinct) positions: 0 (one place), 1 (line), 2 (plane), 3.
    degenerate_pairs : list[(str, str, float)]
        Pairs closer than ``min_separation`` (m), as ``(name_a, name_b, distance_m)``.
    collinear : bool
        All distinct positions within ``tolerance`` of one line (and at least two distinct positions).
    coplanar : bool
        All within ``tolerance`` of one plane but not collinear (and at least three distinct positions).
    axis : ndarray (3,) or None
        Unit direction of the line (collinear).
    normal : ndarray (3,) or None
        Unit normal of the plane (coplanar).
    point : ndarray (3,)
        Centroid of the positions, m (a point on the line or plane).
    thickness : float
        Largest distance (m) of a microphone from the best-fit line (collinear) or plane (otherwise).
    outside_grid : list[str]
        Microphones outside the grid box (their pairs' lookups still work; worth a warning).
    mirror_in_grid_fraction : float or None
        Coplanar only: share of the grid cells whose mirror image across the plane is a different cell
        of the grid (1: the ambiguity affects the whole grid, 0: the grid lies on one side).
    resolvable : str
        One sentence: what can and cannot be resolved.
    warnings : list[str]
        One line per problem.

    """

    names: List[str]
    rank: int
    degenerate_pairs: list = field(default_factory=list)
    collinear: bool = False
    coplanar: bool = False
    axis: Optional[np.ndarray] = None
    normal: Optional[np.ndarray] = None
    point: Optional[np.ndarray] = None
    thickness: float = 0.0
    outside_grid: list = field(default_factory=list)
    mirror_in_grid_fraction: Optional[float] = None
    resolvable: str = ''
    warnings: list = field(default_factory=list)

    @property
    def full_3d(self):
        """True when positions in 3D are resolvable (rank 3, at least one usable pair)."""
        return self.rank == 3

    def summary(self):
        """Return one log line: the resolvable sentence followed by the warnings."""
        return '; '.join([self.resolvable] + [w for w in self.warnings if w != self.resolvable])


def _fmt(v):
    return '(' + ', '.join(f'{x:.2f}'.replace('-0.00', '0.00') for x in np.asarray(v, dtype=float)) + ')'


def _mirror_fraction(grid, point, normal):
    flat = np.arange(0, grid.n_cells, max(1, grid.n_cells // _MIRROR_SAMPLE))
    ix, iy, iz = np.unravel_index(flat, grid.shape)
    cells = np.stack([grid.axis_centers(0)[ix], grid.axis_centers(1)[iy], grid.axis_centers(2)[iz]], axis=1)
    d = (cells - point) @ normal
    mirrored = cells - 2.0 * d[:, None] * normal[None, :]
    idx = grid.index_of(mirrored)
    own = grid.index_of(cells)
    return float(np.mean((idx >= 0) & (idx != own))) if cells.size else 0.0


def analyze_geometry(positions, names=None, grid: Optional[GridSpec] = None,
                     min_separation=DEFAULT_MIN_SEPARATION, tolerance=DEFAULT_FLAT_TOLERANCE):
    """
    Analyse microphone ``positions`` (n, 3) in metres (world frame when ``grid`` is given).

    ``names`` (n,) labels them (default ``mic0``...); ``grid`` enables the outside-the-grid check and the
    mirror check of a coplanar set; ``min_separation`` (m) is the degenerate-pair distance (the one the
    localiser uses to drop pairs); ``tolerance`` (m) how far from a line or plane still counts as on it.
    Returns a ``GeometryReport``; raises ``ValueError`` for positions that are not a finite (n, 3) array.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f'positions must have shape (n, 3), got {p.shape}')
    if not np.all(np.isfinite(p)):
        raise ValueError('positions must be finite')
    n = p.shape[0]
    names = [f'mic{i}' for i in range(n)] if names is None else [str(x) for x in names]
    if len(names) != n:
        raise ValueError(f'{len(names)} names for {n} positions')
    report = GeometryReport(names=names, rank=0, point=p.mean(axis=0) if n else np.zeros(3))
    distinct = _note_degenerate_pairs(report, p, min_separation)
    if grid is not None and n:
        _note_outside_grid(report, p, grid)
    q = p[distinct]
    k = q.shape[0]
    if k < 2:
        report.rank = 0
        report.resolvable = (f'{n} microphone{"s" if n != 1 else ""} at {"one place" if n else "no place"}: '
                             f'no delay information, nothing is resolvable')
        report.warnings.append(report.resolvable)
        return report
    centre = q.mean(axis=0)
    report.point = centre
    _, _, vt = np.linalg.svd(q - centre, full_matrices=False)
    # distance of each microphone from the best line and plane through the centroid
    off_line = np.linalg.norm((q - centre) - np.outer((q - centre) @ vt[0], vt[0]), axis=1)
    line_thickness = float(off_line.max())
    if line_thickness <= tolerance:
        return _collinear(report, [names[i] for i in distinct], vt[0], line_thickness)
    normal = vt[2] if vt.shape[0] == 3 else np.cross(vt[0], vt[1])
    normal = normal / np.linalg.norm(normal)
    normal = normal * (1 if normal[np.argmax(np.abs(normal))] > 0 else -1)
    plane_thickness = float(np.max(np.abs((q - centre) @ normal)))
    if k == 3 or plane_thickness <= tolerance:
        return _coplanar(report, k, centre, normal, plane_thickness, grid)
    report.rank = 3
    report.thickness = plane_thickness
    report.resolvable = (f'{k} microphones span 3D (up to {plane_thickness:.3g} m off their best plane): '
                         f'3D positions are resolvable')
    return report


def _note_degenerate_pairs(report, p, min_separation):
    """Record the pairs closer than ``min_separation`` m (and warn); return the distinct positions' rows."""
    names = report.names
    distinct = []
    for a in range(p.shape[0]):
        for b in range(a + 1, p.shape[0]):
            dist = float(np.linalg.norm(p[a] - p[b]))
            if dist < min_separation:
                report.degenerate_pairs.append((names[a], names[b], dist))
        if all(np.linalg.norm(p[a] - p[k]) >= min_separation for k in distinct):
            distinct.append(a)
    for a, b, dist in report.degenerate_pairs:
        report.warnings.append(f'microphones {a} and {b} are at the same place ({dist * 1000:.2f} mm apart): '
                               f'their pair carries no delay information and is dropped')
    return distinct


def _note_outside_grid(report, p, grid):
    """Record (and warn about) the microphones outside the grid box."""
    inside = grid.index_of(p) >= 0
    out = [report.names[i] for i in np.flatnonzero(~inside)]
    report.outside_grid = out
    if out:
        report.warnings.append(f'microphone{"s" if len(out) > 1 else ""} {", ".join(out)} outside the grid '
                               f'{grid.min.tolist()}..{grid.max.tolist()} m: still used, but a source near '
                               f'{"them" if len(out) > 1 else "it"} may be outside the grid')


def _collinear(report, distinct_names, direction, thickness):
    """Fill ``report`` for distinct positions on one line along ``direction`` (3,)."""
    report.rank = 1
    report.collinear = True
    report.axis = direction * (1 if direction[np.argmax(np.abs(direction))] > 0 else -1)
    report.thickness = thickness
    if len(distinct_names) == 2:
        report.resolvable = (f'only two distinct microphone positions ({", ".join(distinct_names)}): one '
                             f'delay, so only a hyperboloid about the axis {_fmt(report.axis)} is resolvable '
                             f'- in the far field the angle from that axis (a cone)')
    else:
        report.resolvable = (f'{len(distinct_names)} microphones collinear along {_fmt(report.axis)}: only '
                             f'the angle from that axis is resolvable (a cone about it; rotations about the '
                             f'axis are invisible)')
    report.warnings.append(report.resolvable)
    return report


def _coplanar(report, k, centre, normal, thickness, grid):
    """Fill ``report`` for ``k`` distinct positions in one plane (``normal`` (3,) through ``centre``)."""
    report.rank = 2
    report.coplanar = True
    report.normal = normal
    report.thickness = thickness
    text = (f'{k} microphones coplanar (normal {_fmt(normal)}, through {_fmt(centre)} m): a source and '
            f'its mirror image across that plane cannot be told apart (which side of the plane is '
            f'unknown)')
    if grid is not None:
        frac = _mirror_fraction(grid, centre, normal)
        report.mirror_in_grid_fraction = frac
        if frac == 0.0:
            text += '; the grid lies on one side of the plane, so this does not matter here'
        else:
            text += f'; {frac:.0%} of the grid cells have their mirror image inside the grid'
    report.resolvable = text
    if grid is None or report.mirror_in_grid_fraction:
        report.warnings.append(text)
    return report
