# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Floor-reflection evidence: tells a source from its mirror image across a (nearly) flat microphone array.

Direct-path TDOAs cannot tell a source from its mirror image across the plane of the microphones: with
all microphones at 1.0-1.2 m height (robot microphones at 1.2 m, wireless ones on tables) the evidence
grid holds two clusters of equal peak log-odds, one above and one below that plane, and which of them
ranks first is a matter of discretisation.  The floor breaks the symmetry: a source at ``s`` has a floor
image at ``s* = (x, y, 2 f - z)`` (``f`` the floor height), which every microphone pair hears as a second,
weaker source, so each pair's GCC-PHAT has a peak at the image's TDOA ``(|s* - b| - |s* - a|) / c``.
The mirror hypothesis ``s'`` has the same direct TDOAs but a different floor image, hence other image
TDOAs.  Measured on random scenes (``scenes.random_scene``, dev seeds 1056, 1092, 1000): the image-TDOA
energy summed over 40 packets and 6 pairs is 8.9-11.3 at the true source, 3.1-5.6 at its mirror and
2.6-3.2 +- 1.0-1.7 at random points.

``FloorReflection`` keeps, per microphone geometry (consecutive packets whose pair lookups did not
change, e.g. the packets at one robot stop), the sum of each pair's GCC-PHAT table, and scores a point by
that summed energy at the point's floor-image TDOAs.  The image peak is about a sample (3 cm of path)
wide and a cluster centroid only cell-accurate, so the point is first refined to the position of largest
direct-path energy within a few centimetres (which a source and its mirror share), and the image energy
is read there.
"""

from collections import deque

import numpy as np


class _PairGeometry:
    """A pair's positions (3,) m, table half range (s) and table length, as its lookup was built."""

    __slots__ = ('pos_a', 'pos_b', 'max_delay', 'n_table')

    def __init__(self, pos_a, pos_b, max_delay, n_table):
        self.pos_a, self.pos_b, self.max_delay, self.n_table = pos_a, pos_b, max_delay, n_table

    def same_as(self, other):
        return (self.n_table == other.n_table and self.max_delay == other.max_delay
                and np.array_equal(self.pos_a, other.pos_a) and np.array_equal(self.pos_b, other.pos_b))


class _Group:
    """
    One microphone geometry: its pairs and their summed tables, laid out for one gather per point.

    ``mics`` (m, 3) are the distinct microphone positions, ``ia`` / ``ib`` (p,) index them per pair;
    ``flat`` holds the p tables end to end from ``offset`` (p,) on.
    """

    __slots__ = ('geometry', 'mics', 'ia', 'ib', 'max_delay', 'scale', 'last', 'offset', 'flat')

    def __init__(self, geometry, tables):
        self.geometry = geometry
        pos = []

        def index_of(p):
            for i, q in enumerate(pos):
                if np.array_equal(p, q):
                    return i
            pos.append(p)
            return len(pos) - 1

        self.ia = np.array([index_of(g.pos_a) for g in geometry], dtype=np.intp)
        self.ib = np.array([index_of(g.pos_b) for g in geometry], dtype=np.intp)
        self.mics = np.array(pos, dtype=float).reshape(-1, 3)
        self.max_delay = np.array([g.max_delay for g in geometry])
        n_table = np.array([g.n_table for g in geometry], dtype=np.intp)
        self.scale = (n_table - 1) / (2.0 * self.max_delay)
        self.last = n_table - 1
        self.offset = np.concatenate([[0], np.cumsum(n_table)[:-1]]).astype(np.intp)
        self.flat = np.concatenate([np.asarray(t, dtype=np.float64) for t in tables])

    def add(self, tables):
        self.flat += np.concatenate([np.asarray(t, dtype=np.float64) for t in tables])

    def _delays(self, pts, speed_of_sound):
        dist = np.sqrt(((pts[:, None, :] - self.mics[None, :, :]) ** 2).sum(axis=2))      # (n, m)
        return (dist[:, self.ib] - dist[:, self.ia]) / speed_of_sound                       # (n, p)

    def energy(self, pts, speed_of_sound, images=None, min_separation=0.0):
        """
        Return the tables' summed values, shape (n,), at the TDOAs of ``pts`` (n, 3) or of ``images``.

        With ``images``, a pair whose image TDOA is within ``min_separation`` s of the direct TDOA adds
        nothing: its table cannot tell the reflection from the direct sound there.
        """
        tau = self._delays(pts if images is None else images, speed_of_sound)
        i = np.rint((tau + self.max_delay) * self.scale).astype(np.intp)
        np.clip(i, 0, self.last, out=i)
        e = self.flat[i + self.offset]
        if images is not None and min_separation > 0.0:
            e[np.abs(tau - self._delays(pts, speed_of_sound)) < min_separation] = 0.0
        return e.sum(axis=1)


class FloorReflection:
    """
    Summed GCC-PHAT tables per microphone geometry, scored at floor-image TDOAs.

    Parameters
    ----------
    floor_height : float
        World z of the floor, m (the odometry frame's ground plane: 0).
    speed_of_sound : float
        m/s.
    max_geometries : int
        Geometries kept (oldest dropped): bounds memory to about ``max_geometries * n_pairs * n_table``
        float32 values.
    neighbourhood : float
        Half width (m) of the cube around a scored point searched for the best direct-path energy.
    step : float
        Spacing (m) of the search points inside that cube.
    image_separation : float
        m of path: a pair's floor-image TDOA closer than this to its direct TDOA is not counted as image
        evidence (``energy``); 0.06 m is two samples at 11025 Hz, about the GCC-PHAT main lobe.

    """

    def __init__(self, floor_height=0.0, speed_of_sound=343.0, max_geometries=64, neighbourhood=0.06,
                 step=0.02, image_separation=0.06):
        self.floor_height = float(floor_height)
        self.speed_of_sound = float(speed_of_sound)
        if not np.isfinite(self.floor_height):
            raise ValueError(f'floor_height must be finite, got {floor_height}')
        if not self.speed_of_sound > 0:
            raise ValueError(f'speed_of_sound must be positive, got {speed_of_sound}')
        self.image_separation = float(image_separation)
        if not self.image_separation >= 0:
            raise ValueError(f'image_separation must be >= 0 m, got {image_separation}')
        self.max_geometries = int(max_geometries)
        if self.max_geometries < 1:
            raise ValueError(f'max_geometries must be >= 1, got {max_geometries}')
        r = np.arange(-float(neighbourhood), float(neighbourhood) + 1e-9, float(step))
        self._offsets = np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3)
        self._groups = deque(maxlen=self.max_geometries)
        self.n_packets = 0

    def reset(self):
        """Forget every stored table."""
        self._groups.clear()
        self.n_packets = 0

    @property
    def n_geometries(self):
        """Geometries currently stored."""
        return len(self._groups)

    def add(self, pair_tables):
        """
        Add one packet's tables: list of ``(lookup, table (n_table,))`` from ``SpatialLikelihood``.

        ``lookup`` carries ``pos_a``, ``pos_b`` (3,) m, ``max_delay`` s and ``n_table``; the table samples
        ``[-max_delay, max_delay]`` regularly.  A packet whose pairs were built for the same positions as
        the last geometry's (lookups not rebuilt: microphones within the move tolerance) is summed into it.
        """
        if not pair_tables:
            return
        # only the geometry is kept, not the lookup objects: holding those would keep their (n_cells,)
        # index arrays alive after the likelihood's cache has let them go
        geometry = [_PairGeometry(lk.pos_a.copy(), lk.pos_b.copy(), float(lk.max_delay), int(lk.n_table))
                    for lk, _ in pair_tables]
        for g, (_, t) in zip(geometry, pair_tables):
            if len(t) != g.n_table:
                raise ValueError(f'a pair table has {len(t)} entries, its lookup says {g.n_table}')
        last = self._groups[-1] if self._groups else None
        same = (last is not None and len(last.geometry) == len(geometry)
                and all(g.same_as(h) for g, h in zip(last.geometry, geometry)))
        if same:
            last.add([t for _, t in pair_tables])
        else:
            self._groups.append(_Group(geometry, [t for _, t in pair_tables]))
        self.n_packets += 1

    def extend(self, other):
        """
        Add every geometry stored in ``other`` (a ``FloorReflection``) to this one.

        The evidence of independent packets adds, so stores filled separately (e.g. one per recording
        position) can be combined; the tables are copied, ``other`` is left unchanged.
        """
        if not isinstance(other, FloorReflection):
            raise TypeError(f'can only extend with a FloorReflection, got {type(other).__name__}')
        for g in other._groups:
            copy = _Group.__new__(_Group)
            for name in _Group.__slots__:
                setattr(copy, name, getattr(g, name))
            copy.flat = g.flat.copy()
            self._groups.append(copy)
        self.n_packets += other.n_packets

    def energy(self, points, image=False):
        """
        Return the GCC-PHAT energies, shape (n,), summed over the stored packets and pairs at ``points``.

        ``points`` (n, 3) m.  ``image=False``: at their direct-path TDOAs; ``image=True``: at the TDOAs of
        their floor images ``(x, y, 2 f - z)``, where a pair whose image TDOA lies within
        ``image_separation`` m of path (``image_separation / c`` s) of its direct TDOA adds nothing (near
        the floor, or when the pair is symmetric about the point, the reflection falls into the direct
        peak: counting it would count the
        direct sound twice).  Zeros when nothing is stored.
        """
        pts = np.array(points, dtype=float).reshape(-1, 3)
        images = None
        if image:
            images = pts.copy()
            images[:, 2] = 2.0 * self.floor_height - pts[:, 2]
        total = np.zeros(len(pts))
        sep = self.image_separation / self.speed_of_sound
        for g in self._groups:
            total += g.energy(pts, self.speed_of_sound, images, sep)
        return total

    def refine(self, point):
        """
        Sub-cell position (3,) m near ``point`` (3,) m: the search point of largest direct-path energy.

        Returns ``(position, direct energy, floor-image energy at that position)``.
        """
        pts = np.asarray(point, dtype=float).reshape(1, 3) + self._offsets
        if not self._groups:
            return pts[len(pts) // 2], 0.0, 0.0
        direct = self.energy(pts)
        best = int(np.argmax(direct))
        return pts[best], float(direct[best]), float(self.energy(pts[best][None], image=True)[0])

    def score(self, point):
        """
        Floor-image evidence of a source near ``point`` (3,) m: summed GCC-PHAT energy at the image TDOAs.

        The point is first refined on the direct-path energy (``refine``), which a source and its mirror
        share; the image energy is then read at that one position, so no search over noise inflates it.
        """
        return self.refine(point)[2]
