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
import copy

import numpy as np


#: at most this many strided entries of a summed table (100-3000 entries) give its background, their
#: median: a peak spans a few of them, and the median of 256 costs a fraction of the whole table's
BACKGROUND_SAMPLES = 256
#: a residual view scores at most this many points per pass over all stored pairs: 64 geometries of 28
#: pairs make (256, 1792) arrays of 3.7 MB each
STACKED_POINTS = 256


def _covariances(mics, microphones):
    """
    Position covariance (m, 3, 3) m^2 of each of ``mics`` (m, 3) m from ``microphones``.

    ``microphones``: None (all exact) or ``(positions (n, 3) m, uncertainty)`` with ``uncertainty`` None,
    (n,) 1-sigma m or (n, 3, 3) m^2, as ``SpatialLikelihood.compute`` takes them; each of ``mics`` takes the
    nearest position's (a lookup is kept while its microphones move less than its tolerance).
    """
    out = np.zeros((len(mics), 3, 3))
    if microphones is None or microphones[1] is None:
        return out
    positions = np.asarray(microphones[0], dtype=float).reshape(-1, 3)
    u = np.asarray(microphones[1], dtype=float)
    cov = u if u.shape == (len(positions), 3, 3) else u.reshape(-1)[:, None, None] ** 2 * np.eye(3)
    if cov.shape != (len(positions), 3, 3) or not np.all(np.isfinite(cov)):
        raise ValueError(f'microphone uncertainties must be ({len(positions)},) sigmas or '
                         f'({len(positions)}, 3, 3) finite covariances')
    for i, p in enumerate(mics):
        out[i] = cov[int(np.argmin(np.linalg.norm(positions - p, axis=1)))]
    return out


class _PairGeometry:
    """A pair's positions (3,) m, table half range (s) and table length, as its lookup was built."""

    __slots__ = ('pos_a', 'pos_b', 'max_delay', 'n_table', 'key')

    def __init__(self, pos_a, pos_b, max_delay, n_table):
        self.pos_a, self.pos_b, self.max_delay, self.n_table = pos_a, pos_b, max_delay, n_table
        # compared as plain floats: a packet compares every pair with the last geometry's, and a tuple
        # comparison costs a fraction of two numpy array comparisons
        self.key = (n_table, max_delay) + tuple(pos_a.tolist()) + tuple(pos_b.tolist())

    def same_as(self, other):
        return self.key == other.key


class _Group:
    """
    One microphone geometry: its pairs and their summed tables, laid out for one gather per point.

    ``mics`` (m, 3) are the distinct microphone positions, ``ia`` / ``ib`` (p,) index them per pair;
    ``flat`` holds the p tables end to end from ``offset`` (p,) on; ``covariance`` (m, 3, 3) m^2 is each
    microphone's claimed position covariance (zeros: exact).
    """

    __slots__ = ('geometry', 'mics', 'ia', 'ib', 'max_delay', 'scale', 'last', 'offset', 'flat',
                 'covariance', '_background')

    def __init__(self, geometry, tables, microphones=None):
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
        self.covariance = _covariances(self.mics, microphones)
        self._background = None

    def add(self, tables):
        # one concatenation of the tables as they are (float32 to float64 is exact in the add): a float64
        # copy of each of the 28 small tables first cost 8 times as much
        self.flat += np.concatenate(tables)
        self._background = None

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

    def background(self):
        """
        Return the median of each pair's summed table, (p,), over at most BACKGROUND_SAMPLES entries.

        Kept until the tables change (a ``masked`` copy keeps its original's).
        """
        if self._background is None:
            out = np.empty(len(self.offset))
            for j, (start, n) in enumerate(zip(self.offset, self.last + 1)):
                out[j] = np.median(self.flat[start:start + n:max(1, n // BACKGROUND_SAMPLES)])
            self._background = out
        return self._background

    def masked(self, delays, lobe, reach):
        """
        Return a copy of this geometry whose tables hold their ``background`` around ``delays`` and peaks.

        ``delays`` (k, p) s. The peak is the table's largest value within ``reach`` s of a delay; the
        entries from the smaller of the two to the larger, widened by ``lobe`` s each side, are set to the
        table's median. The copy shares everything but ``flat``, and keeps this geometry's ``background``.
        """
        background = self.background()
        out = _Group.__new__(_Group)
        for name in _Group.__slots__:
            setattr(out, name, getattr(self, name))
        out.flat = self.flat.copy()
        idx = np.clip(np.rint((delays + self.max_delay) * self.scale).astype(np.intp), 0, self.last)
        width = np.ceil(reach * self.scale).astype(np.intp)
        pad = np.ceil(lobe * self.scale).astype(np.intp)
        for j, (start, last, w, bg) in enumerate(zip(self.offset, self.last, width, background)):
            table = self.flat[start:start + last + 1]
            for i in idx[:, j]:
                a, b = max(i - w, 0), min(i + w, last)
                peak = a + int(np.argmax(table[a:b + 1]))
                lo, hi = max(min(i, peak) - pad[j], 0), min(max(i, peak) + pad[j], last)
                out.flat[start + lo:start + hi + 1] = bg
        return out


def stacked_geometries(groups):
    """
    Return one ``_Group`` holding every pair of ``groups`` (sequence of ``_Group``), tables end to end.

    Its ``energy`` is the sum of theirs in one pass over all pairs, where a pass per geometry costs most
    with 64 stored geometries; its microphones are each geometry's, in order (``mics`` (sum m, 3) m,
    ``covariance`` (sum m, 3, 3) m^2), and ``ia`` / ``ib`` index them. A copy: the store is left as it is.
    """
    groups = list(groups)
    out = _Group.__new__(_Group)
    n_mics = np.cumsum([0] + [len(g.mics) for g in groups])
    sizes = np.cumsum([0] + [len(g.flat) for g in groups])
    out.geometry = tuple(x for g in groups for x in g.geometry)
    out.mics = np.vstack([g.mics for g in groups]).reshape(-1, 3)
    out.ia = np.concatenate([g.ia + k for g, k in zip(groups, n_mics)]).astype(np.intp)
    out.ib = np.concatenate([g.ib + k for g, k in zip(groups, n_mics)]).astype(np.intp)
    for name in ('max_delay', 'scale', 'last'):
        setattr(out, name, np.concatenate([getattr(g, name) for g in groups]))
    out.offset = np.concatenate([g.offset + k for g, k in zip(groups, sizes)]).astype(np.intp)
    out.flat = np.concatenate([g.flat for g in groups])
    out.covariance = np.concatenate([g.covariance for g in groups]).reshape(-1, 3, 3)
    # each group keeps its background until its tables change: only a new geometry's is computed here
    out._background = np.concatenate([g.background() for g in groups])
    return out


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

    def microphone_height_span(self):
        """Height range (m) of the microphones of every stored geometry (0 when nothing is stored)."""
        if not self._groups:
            return 0.0
        z = np.concatenate([g.mics[:, 2] for g in self._groups])
        return float(z.max() - z.min())

    @property
    def groups(self):
        """The stored geometries, oldest first (``_Group``: microphones, pairs, summed tables)."""
        return tuple(self._groups)

    def add(self, pair_tables, microphones=None):
        """
        Add one packet's tables: list of ``(lookup, table (n_table,))`` from ``SpatialLikelihood``.

        ``lookup`` carries ``pos_a``, ``pos_b`` (3,) m, ``max_delay`` s and ``n_table``; the table samples
        ``[-max_delay, max_delay]`` regularly.  A packet whose pairs were built for the same positions as
        the last geometry's (lookups not rebuilt: microphones within the move tolerance) is summed into it.
        ``microphones``: the packet's ``(positions (n, 3) m, uncertainty)`` (``_covariances``), kept with
        a new geometry for ``delay_fit`` (None: every position exact).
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
            self._groups.append(_Group(geometry, [t for _, t in pair_tables], microphones))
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
        return self._sum(self._groups, pts, 0.0 if image else None)

    def _sum(self, groups, pts, image_weight):
        """
        Energies (n,) of ``pts`` (n, 3) m summed over ``groups``.

        ``image_weight`` None: direct path only; 0.0: floor image only; w > 0: direct + w * image.
        """
        total = np.zeros(len(pts))
        if not len(groups) or not len(pts):
            return total
        images = None if image_weight is None else self._images(pts)
        sep = self.image_separation / self.speed_of_sound
        for g in groups:
            if image_weight is None or image_weight > 0.0:
                total += g.energy(pts, self.speed_of_sound)
            if image_weight is not None:
                e = g.energy(pts, self.speed_of_sound, images, sep)
                total += e if image_weight == 0.0 else image_weight * e
        return total

    def _images(self, pts):
        """Floor images (n, 3) m of ``pts`` (n, 3) m: ``(x, y, 2 f - z)``."""
        out = np.array(pts, dtype=float).reshape(-1, 3)
        out[:, 2] = 2.0 * self.floor_height - out[:, 2]
        return out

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


class ResidualView:
    """
    A store's energies with the evidence of located sources taken out (``acoustics.explaining_away``).

    Each located source has, on every pair of every stored geometry, a direct and a floor-image delay. The
    table's largest value within ``reach`` m of path of each is taken as that source's peak there (the
    located position can be a centimetre or two off, and its delays with it), and the entries from the
    delay to that peak, widened by ``lobe`` m of path each side, are set to the table's background, its
    median over BACKGROUND_SAMPLES entries: there the table holds the located source's peak, not evidence
    of another point. The view holds masked copies of the tables (the store is left as it is), stacked
    into one group so that each ``energy`` call is one pass over every stored pair.

    Parameters
    ----------
    floor : FloorReflection
    explained : array-like (k, 3)
        The located sources, m.
    lobe, reach : float
        m of path.
    speed_of_sound : float or None
        m/s (None: the store's; the speed search's view passes its own).

    """

    def __init__(self, floor, explained, lobe, reach, speed_of_sound=None):
        self.floor = floor
        self.speed_of_sound = floor.speed_of_sound if speed_of_sound is None else float(speed_of_sound)
        self.lobe, self.reach = float(lobe), float(reach)
        # every stored geometry as one group: each energy call is one pass over all pairs
        self._groups = self._masked([stacked_geometries(floor._groups)] if floor._groups else [], explained)
        # the store's settings at this view's speed of sound (its tables are not read through it)
        self._reader = copy.copy(floor)
        self._reader.speed_of_sound = self.speed_of_sound

    def _masked(self, groups, explained):
        c = self.speed_of_sound
        src = np.asarray(explained, dtype=float)
        if src.size and (src.ndim != 2 or src.shape[1] != 3 or not np.all(np.isfinite(src))):
            raise ValueError(f'located sources must be finite points (k, 3) m, got shape {src.shape}')
        src = src.reshape(-1, 3)
        both = np.vstack([src, self.floor._images(src)])
        return [g.masked(g._delays(both, c), self.lobe / c, self.reach / c) for g in groups]

    def explaining(self, point):
        """Return this view with one more located source, at ``point`` (3,) m, taken out as well."""
        out = copy.copy(self)
        out._groups = self._masked(self._groups, np.asarray(point, dtype=float).reshape(1, 3))
        return out

    def energy(self, points, image_weight):
        """
        Energies (n,) at ``points`` (n, 3) m, with the located sources' peaks taken out.

        Direct + ``image_weight`` x floor image, as ``FloorReflection._sum`` weighs them (None: direct path
        only, 0: image only), at this view's speed of sound.
        """
        pts = np.array(points, dtype=float).reshape(-1, 3)
        # a bounded number of points per pass: each pass holds (points, all stored pairs) arrays
        out = [self._reader._sum(self._groups, pts[i:i + STACKED_POINTS], image_weight)
               for i in range(0, len(pts), STACKED_POINTS)]
        return np.concatenate(out) if out else np.zeros(0)


class EnergyCache:
    """
    Direct + weighted floor-image energies of point sets that are asked for again and again.

    Why: the fusion scores the same cluster cells packet after packet, and between two packets only the
    newest geometry of its ``FloorReflection`` changes (packets are summed into it) while one geometry may
    be added and, once ``max_geometries`` are stored, the oldest dropped. Re-reading every stored geometry
    at every point on every packet would take about 80 % of the fusion node's time on a driving robot. An
    entry keeps its points' energy summed over the frozen geometries (all but the newest); ``start`` adds
    the geometries frozen since and subtracts those dropped, and ``energy`` reads only the newest one
    fresh, so a packet costs about three geometries' worth instead of ``max_geometries``. The sums match a
    fresh ``FloorReflection`` read to rounding (float64; added and subtracted in another order).

    Entries not asked for during a round (from one ``start`` to the next) are forgotten, which bounds
    memory to the points of one round.

    Parameters
    ----------
    image_weight : float
        Weight of the floor-image energy, as ``FloorReflection._sum``: the energy is
        ``direct + image_weight * image`` (> 0), or the direct path alone (None).

    """

    def __init__(self, image_weight=0.5):
        self.image_weight = None if image_weight is None else float(image_weight)
        if self.image_weight is not None and not self.image_weight > 0.0:
            raise ValueError(f'image_weight must be > 0 or None, got {image_weight}')
        self._floor = None
        self._frozen = []       # the geometries (group objects) the entries' sums hold
        self._entries = {}      # key -> [points (k, 3), frozen energy (k,), used in this round]
        self._live = None
        self.hits = 0
        self.misses = 0

    def start(self, floor):
        """
        Begin a round over ``floor`` (a ``FloorReflection``): bring the kept entries up to date.

        Entries not used in the previous round are forgotten first.  When more geometries changed than
        remain, the entries are recomputed rather than patched.
        """
        if not isinstance(floor, FloorReflection):
            raise TypeError(f'expected a FloorReflection, got {type(floor).__name__}')
        groups = list(floor._groups)
        frozen = groups[:-1]
        self._live = groups[-1] if groups else None
        self._entries = {k: v for k, v in self._entries.items() if v[2]}
        for v in self._entries.values():
            v[2] = False
        if floor is not self._floor:
            self._floor, self._frozen, self._entries = floor, [], {}
        # identities are safe: ``_frozen`` holds its groups alive, so no new group can reuse their ids
        held = {id(g) for g in self._frozen}
        now = {id(g) for g in frozen}
        added = [g for g in frozen if id(g) not in held]
        removed = [g for g in self._frozen if id(g) not in now]
        if self._entries and (added or removed):
            keys = list(self._entries)
            pts = np.concatenate([self._entries[k][0] for k in keys])
            if len(added) + len(removed) > len(frozen):
                delta = floor._sum(frozen, pts, self.image_weight)
                base = 0.0
            else:
                delta = (floor._sum(added, pts, self.image_weight)
                         - floor._sum(removed, pts, self.image_weight))
                base = 1.0
            start = 0
            for k in keys:
                entry = self._entries[k]
                n = len(entry[0])
                entry[1] = base * entry[1] + delta[start:start + n]
                start += n
        self._frozen = frozen

    def energy(self, keys, make_points):
        """
        Energies of the point sets named by ``keys`` in the current round.

        ``keys``: hashables, each naming one fixed point set; ``make_points(missing)`` returns, for the
        list of keys not kept, their point sets: a list of (k, 3) arrays, m.  Returns
        ``(points, energy)``: the point sets stacked (n, 3) m in the order of ``keys`` and their
        energies (n,).
        """
        if self._floor is None:
            raise RuntimeError('EnergyCache.energy called before start(floor)')
        floor = self._floor
        missing = [k for k in keys if k not in self._entries]
        self.hits += len(keys) - len(missing)
        self.misses += len(missing)
        if missing:
            new_pts = [np.asarray(p, dtype=float).reshape(-1, 3) for p in make_points(missing)]
            if len(new_pts) != len(missing):
                raise ValueError(f'make_points returned {len(new_pts)} point sets for {len(missing)} keys')
            stacked = np.concatenate(new_pts)
            e = floor._sum(self._frozen, stacked, self.image_weight)
            start = 0
            for k, p in zip(missing, new_pts):
                self._entries[k] = [p, e[start:start + len(p)].copy(), True]
                start += len(p)
        entries = [self._entries[k] for k in keys]
        for v in entries:
            v[2] = True
        if not entries:
            return np.zeros((0, 3)), np.zeros(0)
        pts = np.concatenate([v[0] for v in entries])
        e = np.concatenate([v[1] for v in entries])
        if self._live is not None:
            e = e + floor._sum([self._live], pts, self.image_weight)
        return pts, e
