# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Room acoustics: impulse responses in free field and in a shoebox room (image sources + diffuse tail).

A shoebox room's response is the image-source method for the early part and a stochastic diffuse tail
after it; the tail is a field of plane waves, so it is coherent between nearby microphones as
``sin(k d) / (k d)``. Every path has an exact fractional delay (``fractional_delay``).
"""

from dataclasses import dataclass
import functools
import math

import numpy as np
from scipy import signal as sps

from dynarray_ros.simulation.fractional_delay import (delay_and_sum, fast_taps, fractional_delay_taps,
                                                      SINC_HALF_WIDTH)
from dynarray_ros.simulation.noise_signals import fibonacci_sphere, seed_from

_MIN_DISTANCE = 0.01  # m; closer paths are clamped to keep 1/r finite
HIGHPASS_HZ = 40.0    # corner of the high-pass applied to every room impulse response


@dataclass
class ImpulseResponse:
    """
    A sampled impulse response from a point source to a point receiver.

    ``taps[i]`` is the response at time ``(i - lead) / sample_rate`` s after emission; ``lead`` leaves room
    for the acausal half of the fractional-delay interpolator of the earliest arrival.
    """

    taps: np.ndarray
    lead: int
    sample_rate: float


def paths_response(delays_s, gains, sample_rate, length, fast=True):
    """Sum windowed-sinc impulses: delays (k,) s, gains (k,) -> taps (length,), lead SINC_HALF_WIDTH."""
    w = SINC_HALF_WIDTH
    tau = np.asarray(delays_s, float) * sample_rate
    n0 = np.floor(tau)
    taps = (fast_taps if fast else fractional_delay_taps)(tau - n0) * np.asarray(gains, float)[:, None]
    idx = (n0.astype(np.int64)[:, None] + np.arange(-w + 1, w + 1)[None, :]) + w
    keep = (idx >= 0) & (idx < length)
    return np.bincount(idx[keep], weights=taps[keep], minlength=length)[:length]


def free_field_response(source, mic, sample_rate, speed_of_sound=343.0):
    """
    Direct-path impulse response in free field: delay r / c and amplitude 1 / r (r in m, >= 0.01 m).

    Parameters
    ----------
    source, mic : array_like, shape (3,)
        Positions in m.
    sample_rate : float
        Hz.
    speed_of_sound : float
        m/s.

    """
    r = max(float(np.linalg.norm(np.asarray(mic, float) - np.asarray(source, float))), _MIN_DISTANCE)
    length = int(math.floor(r / speed_of_sound * sample_rate)) + 2 * SINC_HALF_WIDTH + 1
    taps = paths_response([r / speed_of_sound], [1.0 / r], sample_rate, length)
    return ImpulseResponse(taps, SINC_HALF_WIDTH, float(sample_rate))


def schroeder_rt60(taps, sample_rate, decay_db=(-5.0, -25.0)):
    """
    Reverberation time from Schroeder backward integration of an impulse response.

    A line is fitted to the energy decay curve between ``decay_db[0]`` and ``decay_db[1]`` (T20 by default)
    and extrapolated to -60 dB.

    Parameters
    ----------
    taps : array_like, shape (n,)
        Impulse response.
    sample_rate : float
        Hz.
    decay_db : (float, float)
        Start and end of the fitted range, dB (negative, start > end).

    Returns
    -------
    rt60 : float
        s.

    """
    h = np.asarray(taps, float)
    edc = np.cumsum((h ** 2)[::-1])[::-1]
    if edc[0] <= 0:
        raise ValueError('impulse response has no energy')
    edc_db = 10 * np.log10(np.maximum(edc / edc[0], 1e-300))
    hi, lo = decay_db
    sel = np.nonzero((edc_db <= hi) & (edc_db >= lo))[0]
    if len(sel) < 10:
        raise ValueError('energy decay curve does not span %s dB; the response is too short' % (decay_db,))
    t = sel / float(sample_rate)
    slope, _ = np.polyfit(t, edc_db[sel], 1)
    return -60.0 / slope


class ShoeboxRoom:
    """
    Rectangular room ``[0, Lx] x [0, Ly] x [0, Lz]`` with uniform wall absorption set from RT60.

    The response from a source to a microphone is the image-source method (Allen & Berkley) for all images
    arriving within ``ism_time_s`` -- chosen so that about ``max_images`` images contribute, optionally also
    limited by ``max_order`` -- each with 1/r attenuation, ``beta ** order`` wall losses and an exact
    fractional delay. After ``ism_time_s`` a stochastic late tail continues: a diffuse field of plane waves
    (so that it is coherent between nearby microphones as ``sin(kd)/(kd)``) whose envelope decays by 60 dB
    per ``rt60_s`` and whose level matches the image-source energy just before the crossover.

    Parameters
    ----------
    dimensions : array_like, shape (3,)
        Room size in m.
    rt60_s : float
        Reverberation time in s (> 0).
    absorption_model : {'fitted', 'eyring', 'sabine'}
        How RT60 sets the uniform absorption coefficient alpha. 'eyring'/'sabine' use those formulas; the
        image-source energy of a shoebox then decays more slowly than the formula says (axial and grazing
        paths hit few walls), so 'fitted' (default) solves for the alpha at which the Schroeder T20 of a
        typical source/receiver response (image energies plus tail) equals ``rt60_s``.
    max_images : int
        Bound on the number of image sources (sets the image-source duration).
    max_order : int or None
        Optional cap on the reflection order of the images.
    late_tail : bool
        Add the stochastic tail after the image-source part.
    max_rir_s : float
        Bound on the impulse-response length in s; the default length covers the direct sound plus rt60_s
        (60 dB of decay).
    speed_of_sound : float
        m/s.
    seed : int
        Seed of the late tails (each source/microphone pair has its own, reproducible tail).
    floor_reflection : float or None
        Pressure reflection coefficient of the floor (the z = 0 wall) in [0, 1], frequency-independent
        (e.g. about 0.5 for a carpet's mid-band); None = the walls' ``reflection``. An image reflected
        ``f`` of its ``order`` times by the floor has the gain
        ``reflection ** (order - f) * floor_reflection ** f``.
        RT60 still sets the walls' absorption: a more absorbing floor shortens the actual reverberation.
    mic_orientation : callable or None
        None (default): omnidirectional microphones. Otherwise cardioid microphones: ``mic_orientation(mic)``
        maps a microphone position (3,) m to the unit vector (3,) it faces, and a path arriving from the
        unit direction ``u`` (from the microphone towards the image) is weighted by ``(1 + u . o) / 2``;
        the late tail's plane waves are weighted alike (its level still follows the weighted early part).
        The estimator assumes omnidirectional microphones: this is a model mismatch for robustness tests.

    """

    def __init__(self, dimensions, rt60_s, absorption_model='fitted', max_images=6000, max_order=None,
                 late_tail=True, max_rir_s=1.0, speed_of_sound=343.0, seed=0, n_tail_directions=64,
                 floor_reflection=None, mic_orientation=None):
        dims = np.asarray(dimensions, dtype=float).reshape(-1)
        if dims.shape != (3,) or not np.all(np.isfinite(dims)) or np.any(dims <= 0):
            raise ValueError('room dimensions must be three positive lengths in m, got %r' % (dimensions,))
        if not rt60_s > 0:
            raise ValueError('rt60_s must be positive, got %r' % (rt60_s,))
        self.dimensions = dims
        self.rt60_s = float(rt60_s)
        self.speed_of_sound = float(speed_of_sound)
        self.volume = float(np.prod(dims))
        self.surface = float(2 * (dims[0] * dims[1] + dims[0] * dims[2] + dims[1] * dims[2]))
        k = 24.0 * math.log(10.0) / self.speed_of_sound * self.volume / (self.surface * self.rt60_s)
        if absorption_model == 'sabine':
            alpha = k
        elif absorption_model == 'eyring':
            alpha = 1.0 - math.exp(-k)
        elif absorption_model == 'fitted':
            alpha = None
        else:
            raise ValueError("absorption_model must be 'fitted', 'eyring' or 'sabine', got %r"
                             % (absorption_model,))
        if alpha is not None and alpha >= 1.0:
            raise ValueError('rt60_s=%.3f s is too short for a %s m room (absorption >= 1)'
                             % (rt60_s, dims.tolist()))
        self.max_images = int(max_images)
        self.max_order = None if max_order is None else int(max_order)
        self.late_tail = bool(late_tail)
        self.max_rir_s = float(max_rir_s)
        self.seed = int(seed)
        # images within radius R of a point: about (4/3) pi R^3 / V
        radius = (3.0 * self.volume * self.max_images / (4.0 * math.pi)) ** (1.0 / 3.0)
        self.ism_time_s = radius / self.speed_of_sound
        self._tail_dirs = fibonacci_sphere(int(n_tail_directions))
        self._image_cache = {}
        self._rir_cache = {}
        self._tail_noise_cache = {}
        if alpha is None:
            alpha = self._fit_absorption(1.0 - math.exp(-k))
        self.absorption = alpha
        self.reflection = math.sqrt(1.0 - alpha)
        if floor_reflection is not None:
            floor_reflection = float(floor_reflection)
            if not 0.0 <= floor_reflection <= 1.0:
                raise ValueError(f'floor_reflection must be in [0, 1], got {floor_reflection}')
        self.floor_reflection = floor_reflection
        self.mic_orientation = mic_orientation

    def _cardioid(self, mic, directions):
        """Cardioid gains (k,) of the microphone at ``mic`` for arrivals from unit ``directions`` (k, 3)."""
        o = np.asarray(self.mic_orientation(mic), float).reshape(3)
        return 0.5 * (1.0 + directions @ (o / np.linalg.norm(o)))

    def _fit_absorption(self, alpha_eyring):
        """Alpha at which the Schroeder T20 of a typical response (energies of the images, tail) is rt60_s."""
        from scipy.optimize import brentq
        src = self.dimensions * np.array([0.3, 0.4, 0.45])
        rcv = self.dimensions * np.array([0.65, 0.6, 0.5])
        pos, order = self.image_sources(src)
        r = np.maximum(np.linalg.norm(pos - rcv, axis=1), _MIN_DISTANCE)
        keep = r <= self.ism_time_s * self.speed_of_sound
        r, order = r[keep], order[keep].astype(float)
        dt = 1e-3
        n_bins = int(math.ceil(self.ism_time_s / dt))
        which = np.minimum((r / self.speed_of_sound / dt).astype(int), n_bins - 1)
        n_tail = int(math.ceil(self.rt60_s * 1.5 / dt))
        t_tail = (n_bins + np.arange(n_tail) + 0.5) * dt
        rate = 6.0 * math.log(10.0) / self.rt60_s
        win = int(0.02 / dt)
        t_win = (n_bins - win / 2.0) * dt

        def t20_error(alpha):
            e = np.bincount(which, weights=(1.0 - alpha) ** order / r ** 2, minlength=n_bins)
            e_tail = np.mean(e[-win:]) * np.exp(-rate * (t_tail - t_win)) if self.late_tail else []
            edc = np.cumsum(np.concatenate([e, e_tail])[::-1])[::-1]
            edc_db = 10 * np.log10(np.maximum(edc / edc[0], 1e-300))
            sel = np.nonzero((edc_db <= -5.0) & (edc_db >= -25.0))[0]
            if len(sel) < 3:
                return -self.rt60_s if alpha > 0.5 else self.rt60_s
            slope = np.polyfit(sel * dt, edc_db[sel], 1)[0]
            return -60.0 / slope - self.rt60_s

        lo, hi = 1e-3, 0.99
        if t20_error(lo) * t20_error(hi) > 0:
            return alpha_eyring
        return float(brentq(t20_error, lo, hi, xtol=1e-5))

    def contains(self, points, margin=0.0):
        """Tell whether points (n, 3) m lie inside the room, ``margin`` m from every wall: (n,) bool."""
        p = np.atleast_2d(np.asarray(points, float))
        return np.all((p >= margin) & (p <= self.dimensions - margin), axis=1)

    def image_sources(self, source):
        """
        Image sources of a source, up to ``ism_time_s`` (and ``max_order``).

        Parameters
        ----------
        source : array_like, shape (3,)
            Source position in m, inside the room.

        Returns
        -------
        positions : ndarray, shape (k, 3)
            Image positions in m (the source itself is order 0).
        orders : ndarray, shape (k,)
            Number of wall reflections of each image.

        """
        return self._images(source)[:2]

    def _images(self, source):
        """`image_sources` plus the number of floor reflections (k,) of each image."""
        src = np.asarray(source, float).reshape(3)
        if not self.contains(src[None])[0]:
            raise ValueError('source %s m lies outside the room %s m'
                             % (src.tolist(), self.dimensions.tolist()))
        key = tuple(np.round(src, 9))
        got = self._image_cache.get(key)
        if got is not None:
            return got
        reach, axes_pos, axes_ord, floor_ord = self._image_axes(src)
        # the lattice is the outer product of the three axes: test distances per axis, then gather the kept
        centre = self.dimensions / 2.0
        d2 = [(axes_pos[ax] - centre[ax]) ** 2 for ax in range(3)]
        inside = d2[0][:, None, None] + d2[1][None, :, None] + d2[2][None, None, :] <= reach * reach
        if self.max_order is not None:
            inside &= (axes_ord[0][:, None, None] + axes_ord[1][None, :, None]
                       + axes_ord[2][None, None, :]) <= self.max_order
        ix, iy, iz = np.nonzero(inside)
        got = (np.stack([axes_pos[0][ix], axes_pos[1][iy], axes_pos[2][iz]], axis=1),
               axes_ord[0][ix] + axes_ord[1][iy] + axes_ord[2][iz], floor_ord[iz])
        if len(self._image_cache) > 64:
            self._image_cache.pop(next(iter(self._image_cache)))
        self._image_cache[key] = got
        return got

    def _image_axes(self, src):
        """
        Per-axis image coordinates of source ``src`` (3,) m: ``(reach m, positions, orders, floor)``.

        Along each axis the images of a shoebox sit at ``(1 - 2 q) s + 2 m L`` (``q`` in {0, 1}, ``m``
        integer) with reflection order ``|m - q| + |m|``: ``|m - q|`` reflections by the wall at 0 and
        ``|m|`` by the wall at ``L``. ``positions`` and ``orders`` hold one (k,) array per axis, covering
        every image within ``reach`` of the room centre; ``floor`` (k,) the z axis's reflections at 0.
        """
        reach = self.ism_time_s * self.speed_of_sound + float(np.linalg.norm(self.dimensions))
        axes_pos, axes_ord = [], []
        for ax in range(3):
            L = self.dimensions[ax]
            m = np.arange(-int(math.ceil(reach / (2 * L))) - 1, int(math.ceil(reach / (2 * L))) + 2)
            mm, qq = np.meshgrid(m, np.array([0, 1]), indexing='ij')
            axes_pos.append(((1 - 2 * qq) * src[ax] + 2 * mm * L).ravel())
            axes_ord.append((np.abs(mm - qq) + np.abs(mm)).ravel())
        return reach, axes_pos, axes_ord, np.abs(mm - qq).ravel()

    def _reference_image_sources(self, source):
        """Compute `image_sources` the direct way (full meshgrid), to test the fast form against."""
        return self._reference_images(source)[:2]

    def _reference_images(self, source):
        src = np.asarray(source, float).reshape(3)
        reach, axes_pos, axes_ord, floor_ord = self._image_axes(src)
        px, py, pz = np.meshgrid(*axes_pos, indexing='ij')
        ox, oy, oz = np.meshgrid(*axes_ord, indexing='ij')
        floor = np.meshgrid(axes_ord[0], axes_ord[1], floor_ord, indexing='ij')[2].ravel()
        pos = np.stack([px.ravel(), py.ravel(), pz.ravel()], axis=1)
        order = (ox + oy + oz).ravel()
        keep = np.linalg.norm(pos - self.dimensions / 2.0, axis=1) <= reach
        if self.max_order is not None:
            keep &= order <= self.max_order
        return pos[keep], order[keep], floor[keep]

    @staticmethod
    @functools.lru_cache(maxsize=8)
    def _highpass(sample_rate):
        return sps.butter(2, HIGHPASS_HZ / (sample_rate / 2.0), btype='high', output='sos')

    def rir_length(self, sample_rate):
        """Return the number of taps of every impulse response of this room at ``sample_rate`` Hz."""
        diag = float(np.linalg.norm(self.dimensions))
        dur = min(diag / self.speed_of_sound + self.rt60_s, self.max_rir_s)
        return int(math.ceil(dur * sample_rate)) + 2 * SINC_HALF_WIDTH + 1

    def impulse_response(self, source, mic, sample_rate):
        """
        Room impulse response from ``source`` (3,) m to ``mic`` (3,) m at ``sample_rate`` Hz.

        Returns
        -------
        ImpulseResponse
            ``rir_length(sample_rate)`` taps; cached per (source, mic) position.

        """
        src = np.asarray(source, float).reshape(3)
        mic = np.asarray(mic, float).reshape(3)
        key = (tuple(np.round(src, 9)), tuple(np.round(mic, 9)), float(sample_rate))
        got = self._rir_cache.get(key)
        if got is not None:
            return got
        ir = self._compute_response(src, mic, float(sample_rate), fast=True)
        if len(self._rir_cache) > 256:
            self._rir_cache.pop(next(iter(self._rir_cache)))
        self._rir_cache[key] = ir
        return ir

    def reference_impulse_response(self, source, mic, sample_rate):
        """`impulse_response` by the direct formulas (no table, no cache), to test the fast path against."""
        return self._compute_response(np.asarray(source, float).reshape(3), np.asarray(mic, float).reshape(3),
                                      float(sample_rate), fast=False)

    def _compute_response(self, src, mic, fs, fast):
        c = self.speed_of_sound
        length = self.rir_length(fs)
        pos, order, floor = self._images(src) if fast else self._reference_images(src)
        dist = np.maximum(np.linalg.norm(pos - mic, axis=1), _MIN_DISTANCE)
        t_cross = self.ism_time_s
        keep = dist / c <= t_cross
        if self.floor_reflection is None:
            gains = self.reflection ** order[keep] / dist[keep]
        else:
            f = floor[keep]
            gains = self.reflection ** (order[keep] - f) * self.floor_reflection ** f / dist[keep]
        if self.mic_orientation is not None:
            gains = gains * self._cardioid(mic, (pos[keep] - mic) / dist[keep][:, None])
        taps = paths_response(dist[keep] / c, gains, fs, length, fast=fast)
        # frequency-independent positive reflections pile up a large DC/infrasonic component (Allen and
        # Berkley's remark); the same causal high-pass on every response keeps all relative delays exact
        taps = sps.sosfilt(self._highpass(fs), taps)
        lead = SINC_HALF_WIDTH
        i_cross = int(t_cross * fs) + lead
        if self.late_tail and i_cross < length - 1:
            taps += self._tail(src, mic, taps, i_cross, fs, length, fast=fast)
        return ImpulseResponse(taps, lead, fs)

    def _tail_noise(self, src, n_rows, n_cols):
        """Return the tail's plane-wave signals of a source, (n_rows, n_cols); shared by its microphones."""
        key = (tuple(np.round(src, 6)), n_rows, n_cols)
        got = self._tail_noise_cache.get(key)
        if got is None:
            rng = np.random.default_rng(seed_from(self.seed, 'tail', np.round(src, 6)))
            got = rng.standard_normal((n_rows, n_cols))
            if len(self._tail_noise_cache) >= 8:
                self._tail_noise_cache.pop(next(iter(self._tail_noise_cache)))
            self._tail_noise_cache[key] = got
        return got

    def _tail(self, src, mic, taps, i_cross, fs, length, fast=True):
        w = SINC_HALF_WIDTH
        win = max(int(0.02 * fs), 8)
        e0 = float(np.mean(taps[max(i_cross - win, 0):i_cross - w] ** 2))  # away from the cut's sinc skirts
        t_ref = (i_cross - w - win / 2.0) / fs
        n_t = length - i_cross
        dirs = self._tail_dirs
        pad = int(math.ceil(float(np.linalg.norm(self.dimensions)) / self.speed_of_sound * fs)) + 2 * w
        tau = -(dirs @ mic) / self.speed_of_sound * fs   # plane-wave delays in samples
        n0 = np.floor(tau).astype(int)
        # a plane wave travelling along d arrives from -d
        weights = None if self.mic_orientation is None else self._cardioid(mic, -dirs)
        if fast:
            noise = self._tail_noise(src, len(dirs), n_t + 2 * pad)
            ftaps = fast_taps(tau - n0)
            if weights is not None:
                ftaps = ftaps * weights[:, None]
            field = delay_and_sum(noise, pad - n0 - w, ftaps, n_t)
        else:
            rng = np.random.default_rng(seed_from(self.seed, 'tail', np.round(src, 6)))
            noise = rng.standard_normal((len(dirs), n_t + 2 * pad))
            ftaps = fractional_delay_taps(tau - n0)
            if weights is not None:
                ftaps = ftaps * weights[:, None]
            field = np.zeros(n_t)
            for k in range(len(dirs)):
                # field[t] = sum_j ftaps[k, j] * noise_k[t - n0 - (j - w + 1)]
                start = pad - n0[k] - w
                seg = noise[k, start:start + n_t + 2 * w - 1]
                field += np.convolve(seg, ftaps[k], mode='valid')
        field /= math.sqrt(len(dirs) if weights is None else float(np.sum(weights ** 2)))
        t = (i_cross + np.arange(n_t)) / fs
        env = np.sqrt(e0) * np.exp(-3.0 * math.log(10.0) * (t - t_ref) / self.rt60_s)
        out = np.zeros(length)
        out[i_cross:] = field * env
        return out
