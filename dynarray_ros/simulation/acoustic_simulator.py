# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The acoustic scene: a sound source in a room plus diffuse ambient, robot ego-noise and sensor noise.

Everything is deterministic given its seeds and can be rendered in arbitrary consecutive pieces: rendering
samples ``[a, b)`` and then ``[b, c)`` gives the same samples as rendering ``[a, c)`` at once, for a fixed
geometry. That is what lets a ROS node stream packets from it.

Levels are in dB relative to the mean square of the source signal, i.e. 0 dB is the power of the direct
sound 1 m from the source in free field (the source signal is the pressure at 1 m; amplitude falls as 1/r).

Diffuse ambient noise is modelled as many mutually uncorrelated plane waves arriving from quasi-uniformly
spread directions (a Fibonacci sphere). Between two microphones a distance ``d`` apart this gives the
spherically isotropic coherence ``sin(k d) / (k d)``, ``k = 2 pi f / c``, for any microphone positions,
also when microphones move between packets, which a frequency-domain coherence mixing model cannot offer.
The room's propagation is ``room_acoustics``, the source signals ``source_signals``.
"""

import math

import numpy as np
from scipy import fft as sp_fft
from scipy import signal as sps

from dynarray_ros.simulation.fractional_delay import (delay_and_sum, fast_taps, fractional_delay_taps,
                                                      SINC_HALF_WIDTH)
from dynarray_ros.simulation.noise_signals import (as_generator, BlockNoise, fibonacci_sphere, seed_from,
                                                   ShapedNoise, spectrum_filter)
from dynarray_ros.simulation.room_acoustics import free_field_response


def perturb_positions(positions, sigma, rng):
    """
    Microphone positions as a noisy localizer would report them.

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        True positions in m.
    sigma : float or array_like, shape (n,)
        Standard deviation of the isotropic Gaussian error per axis, m.
    rng : numpy.random.Generator or int
        Randomness of the errors.

    Returns
    -------
    reported : ndarray, shape (n, 3)

    """
    p = np.asarray(positions, float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError('positions must have shape (n, 3), got %s' % (p.shape,))
    s = np.broadcast_to(np.asarray(sigma, float), (p.shape[0],))
    if np.any(s < 0):
        raise ValueError('sigma must be non-negative')
    return p + as_generator(rng).standard_normal(p.shape) * s[:, None]


def _db_to_amp(db):
    return 0.0 if db is None else 10.0 ** (float(db) / 20.0)


COMPONENTS = ('source', 'ambient', 'ego', 'sensor')


class AcousticScene:
    """
    A sound source in a room (or free field) plus ambient, ego and sensor noise, rendered at microphones.

    Parameters
    ----------
    room : ShoeboxRoom or None
        None for free field.
    source_position : array_like, shape (3,)
        m.
    sample_rate : float
        Hz.
    source_signal : array_like, shape (n,)
        Pressure at 1 m from the source; repeated periodically when ``loop_source`` (else silent outside
        ``[0, n)``). Levels are in dB relative to its mean square.
    ambient_noise_db : float or None
        Level of the diffuse ambient noise at each microphone, dB re the source signal power; None = off.
    ego_noise_db : float or None
        Level of the robot's ego-noise 1 m from its (per-render) position, dB; None = off.
    sensor_noise_db : float or None
        Level of the independent white noise of each microphone, dB; None = off.
    speed_of_sound : float
        m/s; must equal the room's.
    ambient_spectrum : str
        Spectrum of the ambient noise, see ``spectrum_filter``.
    n_diffuse_directions : int
        Number of uncorrelated plane waves forming the diffuse ambient field.
    loop_source : bool
        Repeat the source signal periodically (for streaming); otherwise it plays once from t = 0.
    seed : int
        Seed of all noise components.

    """

    def __init__(self, room, source_position, sample_rate, source_signal, ambient_noise_db=None,
                 ego_noise_db=None, sensor_noise_db=None, speed_of_sound=343.0,
                 ambient_spectrum='ventilation', n_diffuse_directions=128, loop_source=True, seed=0):
        if room is not None and abs(room.speed_of_sound - speed_of_sound) > 1e-9:
            raise ValueError('speed_of_sound %.3f differs from the room\'s %.3f m/s'
                             % (speed_of_sound, room.speed_of_sound))
        self.room = room
        self.source_position = np.asarray(source_position, float).reshape(3)
        if room is not None and not room.contains(self.source_position[None])[0]:
            raise ValueError('source position %s m is outside the room' % (self.source_position.tolist(),))
        self.sample_rate = float(sample_rate)
        sig = np.asarray(source_signal, float).reshape(-1)
        if sig.size == 0 or not np.all(np.isfinite(sig)):
            raise ValueError('source_signal must be a non-empty finite 1D array')
        self.source_signal = sig
        self.signal_power = float(np.mean(sig ** 2))
        if self.signal_power <= 0:
            raise ValueError('source_signal is silent')
        self.ambient_noise_db = ambient_noise_db
        self.ego_noise_db = ego_noise_db
        self.sensor_noise_db = sensor_noise_db
        self.speed_of_sound = float(speed_of_sound)
        self.loop_source = bool(loop_source)
        self.seed = int(seed)
        self._dirs = fibonacci_sphere(int(n_diffuse_directions))
        self._ambient_white = BlockNoise(seed_from(seed, 'ambient'), len(self._dirs))
        self._ambient_taps = spectrum_filter(ambient_spectrum, self.sample_rate)
        rng = np.random.default_rng(seed_from(seed, 'ego-tones'))
        hum = rng.uniform(90.0, 130.0)
        tones = [(hum * k, 0.3 / k, rng.uniform(0, 2 * np.pi)) for k in (1, 2, 3)]
        self._ego = ShapedNoise(seed_from(seed, 'ego'), spectrum_filter('ego', self.sample_rate),
                                self.sample_rate, tones)
        self._sensor_seed = seed_from(seed, 'sensor')
        self._sensor_noise = {}
        self._spectra = {}
        # False: the direct formulas everywhere (reference for tests; the same signals within 1e-9)
        self.fast = True

    # -- signals of the point sources at arbitrary sample ranges
    def _source_segment(self, start, n):
        idx = np.arange(start, start + n)
        if self.loop_source:
            return self.source_signal[idx % self.source_signal.size]
        out = np.zeros(n)
        ok = (idx >= 0) & (idx < self.source_signal.size)
        out[ok] = self.source_signal[idx[ok]]
        return out

    def _response(self, src, mic):
        if self.room is None:
            return free_field_response(src, mic, self.sample_rate, self.speed_of_sound)
        if self.fast:
            return self.room.impulse_response(src, mic, self.sample_rate)
        return self.room.reference_impulse_response(src, mic, self.sample_rate)

    def _spectrum(self, taps, n_fft):
        """Return the rfft of a filter at ``n_fft`` points, cached per filter object while it is in use."""
        key = (id(taps), n_fft)
        got = self._spectra.get(key)
        if got is None or got[0] is not taps:
            got = (taps, np.fft.rfft(taps, n_fft))
            if len(self._spectra) >= 64:
                self._spectra.pop(next(iter(self._spectra)))
            self._spectra[key] = got
        return got[1]

    def _render_point(self, segment_fn, src, mics, a, n):
        out = np.zeros((len(mics), n))
        if not self.fast:
            for m, p in enumerate(mics):
                ir = self._response(src, p)
                L = len(ir.taps)
                seg = segment_fn(a - L + 1 + ir.lead, n + L - 1)
                out[m] = sps.fftconvolve(seg, ir.taps, mode='valid')
            return out
        # microphones whose responses have the same length and lead share one input segment and its FFT;
        # the circular convolution of n_fft >= segment length is exact on the 'valid' part
        groups = {}
        for m, p in enumerate(mics):
            ir = self._response(src, p)
            groups.setdefault((len(ir.taps), ir.lead), []).append((m, ir))
        for (L, lead), members in groups.items():
            seg = segment_fn(a - L + 1 + lead, n + L - 1)
            n_fft = sp_fft.next_fast_len(n + L - 1, real=True)
            spec = np.fft.rfft(seg, n_fft)
            for m, ir in members:
                out[m] = np.fft.irfft(spec * self._spectrum(ir.taps, n_fft), n_fft)[L - 1:L - 1 + n]
        return out

    def _render_diffuse(self, mics, a, n):
        w = SINC_HALF_WIDTH
        lf = len(self._ambient_taps)
        a_ext, n_ext = a - lf + 1, n + lf - 1
        tau = -(mics @ self._dirs.T) / self.speed_of_sound * self.sample_rate   # (n_mics, n_dirs) samples
        n0 = np.floor(tau).astype(np.int64)
        lo = a_ext - int(n0.max()) - w
        hi = a_ext + n_ext - int(n0.min()) + w
        white = self._ambient_white.segment(lo, hi - lo)
        out = np.zeros((len(mics), n))
        n_fft = sp_fft.next_fast_len(n_ext, real=True)
        for m in range(len(mics)):
            starts = a_ext - n0[m] - w - lo
            if self.fast:
                field = delay_and_sum(white, starts, fast_taps(tau[m] - n0[m]), n_ext)
            else:
                ftaps = fractional_delay_taps(tau[m] - n0[m])
                field = np.zeros(n_ext)
                for k in range(len(self._dirs)):
                    s = starts[k]
                    field += np.convolve(white[k, s:s + n_ext + 2 * w - 1], ftaps[k], mode='valid')
            field /= math.sqrt(len(self._dirs))
            if lf == 1:
                out[m] = field
            elif self.fast:
                spec = np.fft.rfft(field, n_fft) * self._spectrum(self._ambient_taps, n_fft)
                out[m] = np.fft.irfft(spec, n_fft)[lf - 1:lf - 1 + n]
            else:
                out[m] = sps.fftconvolve(field, self._ambient_taps, mode='valid')
        return out

    def _render_sensor(self, n_mics, a, n):
        gen = self._sensor_noise.get(n_mics)
        if gen is None:
            gen = self._sensor_noise[n_mics] = BlockNoise(self._sensor_seed, n_mics)
        return gen.segment(a, n)

    def render_components(self, mic_positions, start_s, n_samples, ego_noise_position=None, unit=False,
                          include=COMPONENTS):
        """
        Each component of the microphone signals separately.

        Parameters
        ----------
        mic_positions : array_like, shape (n_mics, 3)
            True microphone positions in m (row i is channel i; the sensor noise of a channel depends on i).
        start_s : float
            Time of the first sample in s (rounded to the nearest sample).
        n_samples : int
            Number of samples per microphone.
        ego_noise_position : array_like, shape (3,) or None
            Where the robot's ego-noise source is during this piece; None = no ego-noise.
        unit : bool
            Render the noise components at 0 dB instead of their set levels (used for calibration).
        include : sequence of str
            Components to render, a subset of ``COMPONENTS``.

        Returns
        -------
        dict
            'source', 'ambient', 'ego', 'sensor' -> ndarray (n_mics, n_samples); components that are
            switched off (level None, or no ego position) are absent.

        """
        mics = np.asarray(mic_positions, float)
        if mics.ndim != 2 or mics.shape[1] != 3 or not np.all(np.isfinite(mics)):
            raise ValueError('mic_positions must be a finite (n_mics, 3) array in m, got shape %s'
                             % (mics.shape,))
        n = int(n_samples)
        if n <= 0:
            raise ValueError('n_samples must be positive, got %r' % (n_samples,))
        bad = set(include) - set(COMPONENTS)
        if bad:
            raise ValueError('unknown components %s; expected a subset of %s' % (sorted(bad), COMPONENTS))
        a = int(round(float(start_s) * self.sample_rate))
        out = {}
        if 'source' in include:
            out['source'] = self._render_point(self._source_segment, self.source_position, mics, a, n)
        if 'ambient' in include and (self.ambient_noise_db is not None or unit):
            g = 1.0 if unit else _db_to_amp(self.ambient_noise_db)
            out['ambient'] = g * self._render_diffuse(mics, a, n)
        if 'ego' in include and ego_noise_position is not None and (self.ego_noise_db is not None or unit):
            ego = np.asarray(ego_noise_position, float).reshape(3)
            if self.room is not None and not self.room.contains(ego[None])[0]:
                raise ValueError('ego-noise position %s m is outside the room' % (ego.tolist(),))
            g = 1.0 if unit else _db_to_amp(self.ego_noise_db)
            out['ego'] = g * self._render_point(self._ego.segment, ego, mics, a, n)
        if 'sensor' in include and (self.sensor_noise_db is not None or unit):
            g = 1.0 if unit else _db_to_amp(self.sensor_noise_db)
            out['sensor'] = g * self._render_sensor(len(mics), a, n)
        return out

    def render(self, mic_positions, start_s, n_samples, ego_noise_position=None):
        """
        Microphone signals: source through the room plus all noise components at their set levels.

        Consecutive calls with ``start_s`` advancing by ``n_samples / sample_rate`` continue each other
        seamlessly for a fixed geometry. When microphones move, each call uses the positions it is given
        (piecewise-static geometry).

        Parameters
        ----------
        mic_positions : array_like, shape (n_mics, 3)
            True positions in m.
        start_s : float
            s.
        n_samples : int
            Number of samples per microphone.
        ego_noise_position : array_like, shape (3,) or None
            Position of the ego-noise source in m during this piece.

        Returns
        -------
        frames : ndarray, shape (n_mics, n_samples)

        """
        comps = self.render_components(mic_positions, start_s, n_samples, ego_noise_position)
        return sum(comps.values())

    def component_powers(self, mic_positions, ego_noise_position=None, unit=False, duration_s=None):
        """
        Mean square of each component at each microphone.

        The source power is measured over one period of the source signal (or ``duration_s``), the noise
        powers over 4 s (or ``duration_s``).

        Returns
        -------
        dict
            component name -> ndarray (n_mics,).

        """
        fs = self.sample_rate
        n_src = int(round(duration_s * fs)) if duration_s else self.source_signal.size
        n_noise = int(round(duration_s * fs)) if duration_s else int(4 * fs)
        comps = self.render_components(mic_positions, 0.0, n_src, include=('source',))
        comps.update(self.render_components(mic_positions, 0.0, n_noise, ego_noise_position, unit,
                                            include=COMPONENTS[1:]))
        return {name: np.mean(x ** 2, axis=1) for name, x in comps.items()}

    def snr_db(self, mic_positions, ego_noise_position=None):
        """Return the SNR at each microphone, dB: source power over the sum of noise powers, (n_mics,)."""
        p = self.component_powers(mic_positions, ego_noise_position)
        noise = sum(v for k, v in p.items() if k != 'source')
        if np.isscalar(noise) and noise == 0:
            return np.full(len(p['source']), np.inf)
        return 10 * np.log10(p['source'] / noise)

    def set_noise_for_snr(self, mic_positions, snr_db, ego_noise_position=None):
        """
        Shift all noise levels by one common offset so that the mean SNR (dB) over the mics is ``snr_db``.

        The ratios between ambient, ego and sensor noise stay as set; at least one must be on.

        Returns
        -------
        offset_db : float
            The shift applied to every noise level.

        """
        levels = {'ambient': self.ambient_noise_db, 'ego': self.ego_noise_db, 'sensor': self.sensor_noise_db}
        if all(v is None for v in levels.values()):
            raise ValueError('set a level for at least one noise component before calibrating the SNR')
        p = self.component_powers(mic_positions, ego_noise_position, unit=True)
        noise_unit = sum(p[k] * 10 ** (levels[k] / 10.0) for k in levels if levels[k] is not None and k in p)
        if np.isscalar(noise_unit):
            raise ValueError('no noise component reaches the microphones (ego-noise without a position?)')
        # mean over mics of 10 log10(S / (g N)) = snr  ->  g in dB is the mean log ratio minus snr
        offset = float(np.mean(10 * np.log10(p['source'] / noise_unit)) - snr_db)
        if self.ambient_noise_db is not None:
            self.ambient_noise_db = self.ambient_noise_db + offset
        if self.ego_noise_db is not None:
            self.ego_noise_db = self.ego_noise_db + offset
        if self.sensor_noise_db is not None:
            self.sensor_noise_db = self.sensor_noise_db + offset
        return offset
