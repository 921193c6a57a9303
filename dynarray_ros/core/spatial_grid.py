# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A regular, world-fixed grid of cubic cells in 3D (or 2D: one z layer).

The cells tile the box ``[min, max]`` exactly: along each axis there are ``(max - min) / resolution``
cells (the extent must be a whole number of cells) and cell ``i`` has its centre at
``min + (i + 0.5) * resolution``.  An axis with ``min == max`` is a single layer whose centre is at
that coordinate, which is how a 2D (x, y) grid is written (``min z == max z``).  Flat cell indices
are C order over (x, y, z): ``flat = (ix * ny + iy) * nz + iz``.
"""

from dataclasses import dataclass

import numpy as np

# relative slack when checking that an extent is a whole number of cells (decimal yaml values)
_MULTIPLE_TOLERANCE = 1e-6
#: beyond this a cell count is not a grid but an overflow; check_grid_memory reports sizes below it
_MAX_CELLS_PER_AXIS = 1e12

# bytes per cell that the localisation pipeline keeps besides the per-pair lookups: float32
# likelihood + float32 gather buffer + float64 log-odds + two float32 scratch arrays of the update
_RESIDENT_BYTES_PER_CELL = 4 + 4 + 8 + 4 + 4
# cells processed at once while (re)building lookups; bounds the transient memory of a rebuild
BUILD_CHUNK_CELLS = 65536


@dataclass(frozen=True, eq=False)
class GridSpec:
    """
    Regular grid of cubic cells.

    Attributes
    ----------
    min : ndarray (3,)
        Lower corner of the box in metres (world frame).
    max : ndarray (3,)
        Upper corner of the box in metres; ``max - min`` must be a whole number of cells per axis,
        or 0 for a single layer.
    resolution : float
        Cell edge length in metres.

    """

    min: np.ndarray
    max: np.ndarray
    resolution: float

    def __post_init__(self):
        lo = np.asarray(self.min, dtype=float)
        hi = np.asarray(self.max, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f'grid min and max must be 3-vectors (x, y, z), got shapes {lo.shape} '
                             f'and {hi.shape}')
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f'grid min/max must be finite, got min={lo.tolist()} max={hi.tolist()}')
        try:
            res = float(self.resolution)
        except (TypeError, ValueError):
            raise ValueError(f'grid resolution must be a number, got {self.resolution!r}') from None
        if not np.isfinite(res) or res <= 0:
            raise ValueError(f'grid resolution must be a positive number of metres, got {self.resolution!r}')
        shape = []
        for axis, name in enumerate('xyz'):
            with np.errstate(over='ignore'):
                extent = hi[axis] - lo[axis]
            if not np.isfinite(extent):
                raise ValueError(f'grid extent along {name} overflows ({lo[axis]:g} m to {hi[axis]:g} m)')
            if extent < 0:
                raise ValueError(f'grid max {name} ({hi[axis]:g} m) is below min {name} ({lo[axis]:g} m)')
            if extent == 0:
                shape.append(1)
                continue
            with np.errstate(over='ignore'):
                cells = extent / res
            if not np.isfinite(cells) or cells > _MAX_CELLS_PER_AXIS:
                raise ValueError(f'grid extent along {name} ({extent:g} m) at resolution {res:g} m would be '
                                 f'{cells:.3g} cells, more than any grid can hold ({_MAX_CELLS_PER_AXIS:g})')
            n = int(round(cells))
            if n < 1 or abs(cells - n) > _MULTIPLE_TOLERANCE * max(1.0, cells):
                raise ValueError(f'grid extent along {name} ({extent:g} m) is not a whole number of '
                                 f'cells of resolution {res:g} m ({cells:.6g} cells)')
            shape.append(n)
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, 'min', lo)
        object.__setattr__(self, 'max', hi)
        object.__setattr__(self, 'resolution', res)
        object.__setattr__(self, '_shape', tuple(shape))

    def __eq__(self, other):
        if not isinstance(other, GridSpec):
            return NotImplemented
        return (np.array_equal(self.min, other.min) and np.array_equal(self.max, other.max)
                and self.resolution == other.resolution)

    def __hash__(self):
        return hash((tuple(self.min), tuple(self.max), self.resolution))

    def __repr__(self):
        return (f'GridSpec(min={self.min.tolist()}, max={self.max.tolist()}, resolution={self.resolution:g}, '
                f'shape={self.shape})')

    @property
    def shape(self):
        """Number of cells per axis, ``(nx, ny, nz)``."""
        return self._shape

    @property
    def n_cells(self):
        """Total number of cells, ``nx * ny * nz``."""
        nx, ny, nz = self._shape
        return nx * ny * nz

    @property
    def is_2d(self):
        """True when the grid has a single z layer."""
        return self._shape[2] == 1

    def axis_centers(self, axis):
        """Cell-centre coordinates (n_axis,) in metres along axis 0, 1 or 2."""
        n = self._shape[axis]
        if self.max[axis] == self.min[axis]:
            return np.array([self.min[axis]])
        return self.min[axis] + (np.arange(n) + 0.5) * self.resolution

    def centers(self, start=0, stop=None):
        """
        Cell centres (n_cells, 3) in metres, C order over (x, y, z).

        ``start``/``stop`` select flat indices ``[start, stop)`` so large grids can be walked in
        chunks without materialising all centres.
        """
        stop = self.n_cells if stop is None else min(int(stop), self.n_cells)
        flat = np.arange(int(start), stop)
        ix, iy, iz = np.unravel_index(flat, self._shape)
        out = np.empty((flat.size, 3))
        out[:, 0] = self.axis_centers(0)[ix]
        out[:, 1] = self.axis_centers(1)[iy]
        out[:, 2] = self.axis_centers(2)[iz]
        return out

    def centers_of(self, cells):
        """Centres (k, 3) in metres of the cells with flat indices ``cells`` (k,)."""
        ix, iy, iz = np.unravel_index(np.asarray(cells, dtype=np.intp), self._shape)
        return np.stack([self.axis_centers(0)[ix], self.axis_centers(1)[iy], self.axis_centers(2)[iz]],
                        axis=1)

    def index_of(self, points):
        """
        Flat cell index (n,) int64 of each point (n, 3) or a single point (3,); -1 when outside.

        Points on the upper boundary belong to the last cell.  On a single-layer axis a point
        belongs to the layer when it is within half a resolution of it.
        """
        p = np.asarray(points, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p)
        if p.shape[-1] != 3 or p.ndim != 2:
            raise ValueError(f'points must have shape (3,) or (n, 3), got {np.shape(points)}')
        idx = np.zeros(p.shape, dtype=np.int64)
        ok = np.all(np.isfinite(p), axis=1)
        for axis in range(3):
            n = self._shape[axis]
            coord = np.where(ok, p[:, axis], self.min[axis])
            if self.max[axis] == self.min[axis]:
                ok &= np.abs(coord - self.min[axis]) <= 0.5 * self.resolution
                continue
            rel = (coord - self.min[axis]) / self.resolution
            i = np.floor(rel).astype(np.int64)
            i[(i == n) & (rel <= n + 1e-9)] = n - 1
            ok &= (i >= 0) & (i < n)
            idx[:, axis] = np.clip(i, 0, n - 1)
        nx, ny, nz = self._shape
        flat = (idx[:, 0] * ny + idx[:, 1]) * nz + idx[:, 2]
        flat[~ok] = -1
        return flat[0] if single else flat

    def memory_bytes(self, n_pairs, lookup_itemsize=4):
        """
        Estimated peak memory (bytes, int) of localising on this grid with ``n_pairs`` microphone pairs.

        Counts the cached per-pair cell -> delay-table lookups (``lookup_itemsize`` bytes per cell and
        pair: 4 for ``SpatialLikelihood``, whose indices are uint16, or uint32 where a pair's stacked table
        passes 65 536 entries; ``likelihood_gather`` reads them as they are), the per-cell likelihood,
        log-odds and scratch arrays, and the bounded transient of a lookup rebuild.  Call it before
        constructing a localiser to refuse a grid too large for memory.
        """
        n_pairs = int(n_pairs)
        if n_pairs < 0:
            raise ValueError(f'n_pairs must be >= 0, got {n_pairs}')
        cells = self.n_cells
        resident = cells * (n_pairs * int(lookup_itemsize) + _RESIDENT_BYTES_PER_CELL)
        # a rebuild holds centres (3 float64) and two distances + a delay (float64) per chunk cell
        transient = min(cells, BUILD_CHUNK_CELLS) * 8 * 6
        return int(resident + transient)


class GridTooLargeError(MemoryError, ValueError):
    """A grid whose localisation would not fit in the memory budget; refused before allocating."""


#: default share of the currently available memory (MemAvailable) a grid may use
DEFAULT_MEMORY_FRACTION = 0.5


def available_memory_bytes(meminfo='/proc/meminfo'):
    """Return the kernel's ``MemAvailable`` estimate in bytes (int), or None where it cannot be read."""
    try:
        with open(meminfo) as f:
            for line in f:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _gigabytes(n):
    return f'{n / 1e9:.1f} GB' if n >= 1e8 else f'{n / 1e6:.1f} MB'


def check_grid_memory(grid: GridSpec, n_pairs, budget_bytes=None, fraction=DEFAULT_MEMORY_FRACTION):
    """
    Refuse a grid whose localisation would not fit in memory, before anything is allocated.

    Parameters
    ----------
    grid : GridSpec
        The grid.
    n_pairs : int
        Microphone pairs whose lookups may be cached at once (``n (n - 1) / 2`` for ``n`` microphones).
    budget_bytes : int or None
        Allowed bytes; None: ``fraction`` of ``MemAvailable`` (no check when that cannot be read).
    fraction : float
        Share of the available memory used when ``budget_bytes`` is None, in (0, 1].

    Returns the bytes needed (``GridSpec.memory_bytes``); raises ``GridTooLargeError`` naming the grid,
    the pairs, the bytes needed and the budget.

    """
    need = grid.memory_bytes(n_pairs)
    source = 'given'
    if budget_bytes is None:
        avail = available_memory_bytes()
        if avail is None:
            return need
        if not 0.0 < float(fraction) <= 1.0:
            raise ValueError(f'fraction must be in (0, 1], got {fraction}')
        budget_bytes = int(avail * float(fraction))
        source = f'{float(fraction):.0%} of MemAvailable {_gigabytes(avail)}'
    if need > budget_bytes:
        nx, ny, nz = grid.shape
        raise GridTooLargeError(
            f'grid {nx}x{ny}x{nz} cells ({grid.n_cells} cells of {grid.resolution:g} m) with {int(n_pairs)} '
            f'microphone pairs needs {_gigabytes(need)} for lookups + evidence; budget '
            f'{_gigabytes(budget_bytes)} ({source}): use a coarser resolution or a smaller box')
    return need
