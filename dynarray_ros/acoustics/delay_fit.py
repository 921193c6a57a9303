# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Delay fit: a source position and the microphones' position errors fitted to the pairs' GCC-PHAT peaks.

Why: the refinement places a source on a lattice 1 cm apart, at the point whose predicted delays collect
the most GCC-PHAT energy, with every microphone where it is told.  A microphone known only to within a
centimetre (a marker located by the camera, a robot's microphone mounted by hand) shifts each of its
pairs' delays by up to 1 cm of path, a third of a sample at 11025 Hz, in a direction of its own; the
energy maximum then sits where the shifted peaks best overlap, centimetres from the source.  This fit
starts at that point and, from the peaks themselves, estimates the source and an offset of each
microphone at once, each offset held to the microphone's claimed covariance.

What it does (``fit_position``):

1. In each stored geometry's summed table (``floor_reflection._Group``) it takes, for every pair, the
   local maximum within ``window`` s of the pair's predicted direct delay, and of its floor-image delay
   where that lies farther than the store's ``image_separation`` from the direct one, interpolated
   between table entries by a parabola.  A delay whose largest value within the window lies on the
   window's edge has no peak there and is not used.
2. A Gauss-Newton step on ``sum((measured - predicted)^2) / delay_sigma^2 + sum(d_i^T C_i^-1 d_i)``
   over the source position and the offsets ``d_i`` of the microphones whose covariance ``C_i`` is not zero;
   the others stay where they are told.  Microphones of different geometries within SAME_MICROPHONE_M
   of each other share one offset: a wireless microphone at rest is heard from every robot stop, and
   that is what makes its offset observable; a robot's microphone has one offset per stop.  At most
   MAX_FREE_MICROPHONES offsets are fitted, those heard from the most geometries.
3. Steps 1 and 2 again from the new prediction, ITERATIONS passes in all.

With no microphone claiming an uncertainty the start is returned unchanged.  The fit is kept only where
its source and offsets collect at least the direct + floor-image energy that the start collects with the
microphones where they are told (``image_weight`` as the refinement's score): a peak taken from a
reflection or the noise can pull the least squares away from what the tables say as a whole.  A fit
that loses energy, moves the source farther than ``max_shift`` from the start, or is singular, returns
the start (``DelayFit.used`` False).
"""

from dataclasses import dataclass

import numpy as np

from dynarray_ros.acoustics.floor_reflection import stacked_geometries


#: microphones of two geometries closer than this are one microphone: closer than any two microphones of
#: an array (robot pairs are 0.1 m apart and more), farther than a camera's jitter on a marker at rest
SAME_MICROPHONE_M = 0.02
#: passes, each taking the peaks at the last pass's prediction and making one Gauss-Newton step (the delays
#: are nearly linear in the parameters over a few centimetres: two steps a pass gave the 60 robustness
#: scenes' estimates to 0.1 mm); the second pass picks up the peaks the start was too far from
ITERATIONS = 3
#: at most this many microphone offsets are fitted (the others held where they are told): the solve grows
#: with the cube of the unknowns, and a driving robot's microphones are new ones in every stored packet
#: (84 along the simulator's tour); 24 cover a stop-and-go tour's (2 per stop) and a dozen wireless ones
MAX_FREE_MICROPHONES = 24


@dataclass
class DelayFit:
    """
    What ``fit_position`` found.

    Attributes
    ----------
    position : ndarray (3,)
        The fitted source position, m (the start when ``used`` is False).
    used : bool
        False: no microphone claims an uncertainty, too few peaks, a singular fit, one beyond
        ``max_shift`` or one collecting less energy than the start.
    n_delays : int
        Delays (direct and floor-image) whose peaks the last pass used.
    offsets : ndarray (k, 3)
        The fitted offsets of the k microphones with an uncertainty, m (world frame).
    rms : float
        Root mean square of the delays' residuals at the fit, s (NaN when no fit was made).

    """

    position: np.ndarray
    used: bool
    n_delays: int
    offsets: np.ndarray
    rms: float = float('nan')


class _Pairs:
    """
    Every stored geometry's pairs stacked as one: tables, microphones, shared identities and their priors.

    ``mics`` (m, 3) m are all the geometries' microphones, ``ia`` / ``ib`` (q,) index them per pair, ``ids``
    (m,) gives each one's identity; ``column`` (n_ids,) is an identity's first Jacobian column (-1: held
    where it is told) and ``prior`` (3 k, 3 k) the inverse covariances of the k free identities.
    """

    def __init__(self, groups):
        one = stacked_geometries(groups)
        self.mics, self.ia, self.ib, self.flat = one.mics, one.ia, one.ib, one.flat
        self.max_delay, self.scale, self.last, self.offset = one.max_delay, one.scale, one.last, one.offset
        cov = one.covariance
        # the first microphone within SAME_MICROPHONE_M of each stands for it
        near = np.linalg.norm(self.mics[:, None, :] - self.mics[None, :, :], axis=2) < SAME_MICROPHONE_M
        first = np.argmax(near, axis=1)
        roots, self.ids = np.unique(first, return_inverse=True)
        root_cov = cov[roots]
        # the offsets fitted: every claimed identity, at most MAX_FREE_MICROPHONES of them, those heard from
        # the most geometries first (a wireless microphone at rest before a driving robot's, whose
        # microphones are somewhere else in every packet)
        group_of = np.repeat(np.arange(len(groups)), [len(g.mics) for g in groups])
        heard = np.bincount(np.unique(self.ids * len(groups) + group_of) // len(groups), minlength=len(roots))
        claimed = np.flatnonzero(np.trace(root_cov, axis1=1, axis2=2) > 0.0)
        order = claimed[np.argsort(-heard[claimed], kind='stable')]
        self.free = np.sort(order[:MAX_FREE_MICROPHONES])
        self.column = np.full(len(roots), -1, dtype=np.intp)
        self.column[self.free] = 3 + 3 * np.arange(len(self.free))
        # a covariance flat in some direction (a planar claim) holds that direction fixed
        blocks = np.linalg.pinv(root_cov[self.free], hermitian=True)
        k = np.arange(len(self.free))
        prior = np.zeros((len(self.free), 3, len(self.free), 3))
        prior[k, :, k, :] = blocks
        prior = prior.reshape(3 * len(self.free), 3 * len(self.free))
        self.prior = prior

    @property
    def n_ids(self):
        return len(self.column)

    def predicted(self, offsets, source, image, floor_height, speed_of_sound):
        """
        Each pair's delay (q,) s at ``source`` (3,) m (its floor image when ``image``), with its Jacobian.

        ``offsets`` (n_ids, 3) m.  Returns ``(tau, d_source (q, 3), u_a (q, 3), u_b (q, 3))``: the delay's
        derivatives by the source and by each end's offset are ``d_source``, ``u_a / c`` and ``-u_b / c``.
        """
        pos = self.mics + offsets[self.ids]
        x = np.array(source, dtype=float)
        sign = np.ones(3)
        if image:
            x[2] = 2.0 * floor_height - x[2]
            sign[2] = -1.0
        va, vb = x - pos[self.ia], x - pos[self.ib]
        ra, rb = np.sqrt((va ** 2).sum(axis=1)), np.sqrt((vb ** 2).sum(axis=1))
        ua, ub = va / ra[:, None], vb / rb[:, None]
        return (rb - ra) / speed_of_sound, (ub - ua) * sign / speed_of_sound, ua, ub

    def peaks(self, tau, window):
        """
        Return each pair's local maximum (q,) s within ``window`` s of its delay ``tau`` (q,) s (NaN: none).

        The maximum is interpolated between table entries by a parabola; one on the window's edge, or a
        window reaching a table's ends, is no local maximum.
        """
        centre = (tau + self.max_delay) * self.scale
        half = window * self.scale
        lo = np.floor(centre - half).astype(np.intp)
        width = np.ceil(centre + half).astype(np.intp) - lo + 1
        steps = np.arange(int(width.max()))
        idx = np.clip(lo[:, None] + steps[None, :], 0, self.last[:, None])
        vals = np.where(steps[None, :] < width[:, None], self.flat[idx + self.offset[:, None]], -np.inf)
        i = np.argmax(vals, axis=1)
        rows = np.arange(len(tau))
        ok = (lo >= 1) & (lo + width <= self.last) & (i > 0) & (i < width - 1)
        y0 = vals[rows, np.maximum(i - 1, 0)]
        y1 = vals[rows, i]
        y2 = vals[rows, np.minimum(i + 1, vals.shape[1] - 1)]
        curve = y0 - 2.0 * y1 + y2
        with np.errstate(invalid='ignore', divide='ignore'):
            frac = np.where(ok & (curve < 0.0), 0.5 * (y0 - y2) / curve, 0.0)
        return np.where(ok, (lo + i + frac) / self.scale - self.max_delay, np.nan)

    def energy(self, offsets, source, image_weight, floor_height, speed_of_sound, separation):
        """Direct + ``image_weight`` x floor-image energy at ``source`` (3,) m, microphones at ``offsets``."""
        direct = self.predicted(offsets, source, False, floor_height, speed_of_sound)[0]
        image = self.predicted(offsets, source, True, floor_height, speed_of_sound)[0]
        total = 0.0
        for tau, w in ((direct, 1.0), (image, image_weight)):
            i = np.clip(np.rint((tau + self.max_delay) * self.scale).astype(np.intp), 0, self.last)
            e = self.flat[i + self.offset]
            if tau is image:
                e = np.where(np.abs(image - direct) < separation, 0.0, e)
            total += w * float(e.sum())
        return total


class _Delays:
    """The peaks of one pass: for the direct path and the floor image, the pairs used and their delays."""

    def __init__(self, pairs, offsets, source, window, floor_height, speed_of_sound, separation):
        direct = pairs.predicted(offsets, source, False, floor_height, speed_of_sound)[0]
        image = pairs.predicted(offsets, source, True, floor_height, speed_of_sound)[0]
        self.blocks = []              # (image flag, pair indices (k,), measured delays (k,) s)
        for flag, tau in ((False, direct), (True, image)):
            m = pairs.peaks(tau, window)
            use = np.isfinite(m)
            if flag:
                use &= np.abs(tau - direct) >= separation
            j = np.flatnonzero(use)
            self.blocks.append((flag, j, m[j]))

    def __len__(self):
        return int(sum(len(b[1]) for b in self.blocks))

    def system(self, pairs, offsets, source, floor_height, speed_of_sound):
        """
        Residuals (q,) s and the Jacobian's nonzeros at the current parameters.

        Each delay depends on the source and on the offsets of its pair's two ends only, so the Jacobian
        is kept as ``(columns (q, 9), values (q, 9))``: the source's 3 columns and each end's 3 (column
        ``n_columns``, a dummy, where that end is held where it is told).
        """
        n = 3 + 3 * len(pairs.free)
        res = np.empty(len(self))
        cols, vals = np.full((len(self), 9), n, dtype=np.intp), np.zeros((len(self), 9))
        cols[:, :3] = np.arange(3)
        r0 = 0
        for flag, j, m in self.blocks:
            tau, ds, ua, ub = pairs.predicted(offsets, source, flag, floor_height, speed_of_sound)
            rows = slice(r0, r0 + len(j))
            res[rows] = m - tau[j]
            vals[rows, :3] = ds[j]
            for k, (end, grad) in enumerate(((pairs.ia[j], ua[j]), (pairs.ib[j], -ub[j]))):
                col = pairs.column[pairs.ids[end]]
                free = col >= 0
                span = slice(3 + 3 * k, 6 + 3 * k)
                cols[rows, span] = np.where(free[:, None], col[:, None] + np.arange(3), n)
                vals[rows, span] = np.where(free[:, None], grad / speed_of_sound, 0.0)
            r0 += len(j)
        return res, (cols, vals)


def _normal_equations(res, jacobian, n):
    """``(J^T J, J^T r)`` of the sparse Jacobian ``(columns, values)`` (``_Delays.system``), n columns."""
    cols, vals = jacobian
    cells = (cols[:, :, None] * (n + 1) + cols[:, None, :]).ravel()
    normal = np.bincount(cells, (vals[:, :, None] * vals[:, None, :]).ravel(), (n + 1) ** 2)
    rhs = np.bincount(cols.ravel(), (vals * res[:, None]).ravel(), n + 1)
    return normal.reshape(n + 1, n + 1)[:n, :n], rhs[:n]


def fit_position(groups, start, window, delay_sigma, max_shift, floor_height=0.0, speed_of_sound=343.0,
                 image_separation=0.06, image_weight=0.5, held_axes=()):
    """``fit_positions`` of one start: its ``DelayFit``."""
    return fit_positions(groups, [start], window, delay_sigma, max_shift, floor_height, speed_of_sound,
                         image_separation, image_weight, held_axes)[0]


def fit_positions(groups, starts, window, delay_sigma, max_shift, floor_height=0.0, speed_of_sound=343.0,
                  image_separation=0.06, image_weight=0.5, held_axes=()):
    """
    Fit a source position and the microphones' offsets to the peaks of ``groups`` from each of ``starts``.

    The geometries are stacked once for all the starts (module docstring for one fit).

    Parameters
    ----------
    groups : sequence of ``floor_reflection._Group``
        The stored geometries (``FloorReflection.groups``), each with its microphones' ``covariance``
        (m, 3, 3) m^2.
    starts : sequence of array_like (3,)
        Where to start, m (the refinement's points), each fitted on its own.
    window : float
        s: how far from its predicted delay a pair's peak is looked for.
    delay_sigma : float
        s: the spread of a peak's delay about the true one.
    max_shift : float
        m: a fit moving the source farther than this from ``start`` is discarded.
    floor_height, speed_of_sound, image_separation : float
        m, m/s, m of path: as the store's.
    image_weight : float
        Weight of the floor-image energy in the check against the start (the refinement's).
    held_axes : sequence of int
        Axes (0 x, 1 y, 2 z) along which the source stays at ``start`` (a grid of one layer: the paper's
        2D localization at a known height).

    Returns
    -------
    list[DelayFit]
        One per start, in order.

    """
    starts = [np.asarray(p, dtype=float).reshape(3) for p in starts]
    groups = list(groups)
    pairs = _Pairs(groups) if groups else None
    if pairs is None or not len(pairs.free):
        return [DelayFit(p.copy(), False, 0, np.zeros((0, 3))) for p in starts]
    settings = (window, delay_sigma, max_shift, floor_height, speed_of_sound,
                image_separation / speed_of_sound, image_weight, held_axes)
    return [_fit_one(pairs, p, *settings) for p in starts]


def _fit_one(pairs, start, window, delay_sigma, max_shift, floor_height, speed_of_sound, separation,
             image_weight, held_axes):
    """One start's ``DelayFit`` on the stacked ``pairs`` (``fit_positions``; ``separation`` in s)."""
    none = DelayFit(start.copy(), False, 0, np.zeros((0, 3)))
    source, offsets = start.copy(), np.zeros((pairs.n_ids, 3))
    delays = None
    for _ in range(ITERATIONS):
        delays = _Delays(pairs, offsets, source, window, floor_height, speed_of_sound, separation)
        if len(delays) < 4:
            return none
        res, jac = delays.system(pairs, offsets, source, floor_height, speed_of_sound)
        free = offsets[pairs.free].reshape(-1)
        normal, rhs = _normal_equations(res, jac, 3 + len(free))
        normal /= delay_sigma ** 2
        normal[3:, 3:] += pairs.prior
        rhs /= delay_sigma ** 2
        rhs[3:] -= pairs.prior @ free
        for axis in held_axes:
            normal[axis, :] = normal[:, axis] = 0.0
            normal[axis, axis], rhs[axis] = 1.0, 0.0
        try:
            step = np.linalg.solve(normal, rhs)
        except np.linalg.LinAlgError:
            return none
        if not np.all(np.isfinite(step)):
            return none
        source = source + step[:3]
        offsets[pairs.free] = (free + step[3:]).reshape(-1, 3)
    if np.linalg.norm(source - start) > max_shift:
        return none
    told = pairs.energy(np.zeros_like(offsets), start, image_weight, floor_height, speed_of_sound, separation)
    if pairs.energy(offsets, source, image_weight, floor_height, speed_of_sound, separation) < told:
        return none
    res, _ = delays.system(pairs, offsets, source, floor_height, speed_of_sound)
    return DelayFit(source, True, len(delays), offsets[pairs.free].copy(), float(np.sqrt(np.mean(res ** 2))))
