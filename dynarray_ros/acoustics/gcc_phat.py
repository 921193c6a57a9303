# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
PHAT-weighted generalized cross-correlation (GCC-PHAT) sampled on a regular delay table.

For microphones ``a`` and ``b`` with one-sided spectra ``X_a``, ``X_b`` the GCC-PHAT energy at the
delay ``tau`` (seconds) is

    E(tau) = Re sum_k w_k G_k / |G_k| exp(j omega_k tau) / sum_k w_k,   G_k = X_b[k] conj(X_a[k]),

over the FFT bins ``k`` inside the frequency band, with ``w_k = 2`` for interior bins and 1 for the
Nyquist bin (so the one-sided sum equals the two-sided one).  The DC bin is always left out: its
phase carries no delay.  ``E`` lies in [-1, 1]; ``E = 1`` means every bin agrees on ``tau``.  When
``b`` hears the sound ``tau0`` seconds after ``a`` (``x_b(t) = x_a(t - tau0)``), ``E`` peaks at
``tau = tau0 = t_b - t_a``, i.e. at ``(|s - b| - |s - a|) / c`` for a source at ``s``.

Evaluating 2000 fractional delays is done exactly (to float64 rounding) with a chirp-z transform
(Bluestein's algorithm): the delays are regularly spaced, so ``E`` at all of them is one convolution
of the cross-spectrum with a chirp, computed with FFTs of length >= n_bins + n_delays - 1.  This
costs two FFTs per pair instead of n_bins * n_delays complex exponentials, and has no
interpolation error (``test_gcc_phat.py`` and ``bench/bench_core.py`` measure the difference from
the direct sum: ~1e-12).  The spatial likelihood's weighted tables (``PlanBatch`` with weights) are
computed in single precision, as they are stored: within ``SINGLE_PRECISION_ULPS`` float32 rounding
steps of the float64 values.

A channel that its hardware delays by a fixed latency ``d`` (s; e.g. a digital wireless receiver) is
advanced before the cross-spectra are formed: ``advance_spectra`` multiplies its spectrum by
``exp(j omega_k d)``.  This is exact, not an interpolation: with latencies ``d_a``, ``d_b`` the pair's
energy becomes ``E(tau + d_b - d_a)`` of the uncorrected channels, i.e. the same as shifting every
pair's delay axis, for one complex multiply per channel and bin.  In the time domain it is a circular
shift of the windowed packet by ``d`` (an integer-sample latency gives exactly the shifted samples), so
the ``d / packet duration`` share of the packet that wraps around is the only approximation against
a channel recorded without latency.

Bins whose cross-power magnitude is below ``eps`` times the pair's largest magnitude are weighted
by ``1 / (eps * max)`` instead of ``1 / |G|`` (no division by ~0), and a pair with an all-zero
channel has zero energy at every delay (never NaN).
"""

from functools import lru_cache

import numpy as np
import scipy.fft
import scipy.signal

DEFAULT_N_DELAYS = 2000
DEFAULT_EPS = 1e-10
#: the weighted (single-precision) energies of ``PlanBatch`` lie within this many float32 rounding steps
#: of the table's largest magnitude from the float64 evaluation: the FFTs' error grows with log2 of their
#: length (about 12 here), and the tables are stored as float32 anyway
SINGLE_PRECISION_ULPS = 16


def delay_table(max_delay_s, n_delays=DEFAULT_N_DELAYS):
    """Regular delay table (n_delays,) in seconds over ``[-max_delay_s, max_delay_s]``, both ends included."""
    max_delay_s = float(max_delay_s)
    n_delays = int(n_delays)
    if not np.isfinite(max_delay_s) or max_delay_s <= 0:
        raise ValueError(f'max_delay_s must be a positive finite number of seconds, got {max_delay_s}')
    if n_delays < 2:
        raise ValueError(f'n_delays must be >= 2, got {n_delays}')
    return np.linspace(-max_delay_s, max_delay_s, n_delays)


def band_bins(n_fft, sample_rate, band=None):
    """
    Return the indices (n_used,) of the one-sided FFT bins used: inside ``band`` = (low, high) Hz, never DC.

    ``band=None`` uses every bin from the first above DC to Nyquist.  Raises ``ValueError`` for an
    empty or inverted band.
    """
    freqs = np.fft.rfftfreq(int(n_fft), 1.0 / float(sample_rate))
    keep = freqs > 0
    if band is not None:
        lo, hi = (float(v) for v in band)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0 or hi <= lo:
            raise ValueError(f'band must be (low, high) Hz with 0 <= low < high, got {band}')
        keep &= (freqs >= lo) & (freqs <= hi)
    bins = np.flatnonzero(keep)
    if bins.size == 0:
        raise ValueError(f'band {band} Hz contains no FFT bin at sample rate {sample_rate} Hz, n_fft {n_fft}')
    return bins


@lru_cache(maxsize=16)
def _window(name, n):
    w = scipy.signal.get_window(name, n, fftbins=True)
    w.setflags(write=False)
    return w


@lru_cache(maxsize=16)
def _window_power(name, n):
    """``sum(w^2)`` of the ``n``-sample window ``name`` (None or ``'boxcar'``: rectangular, ``n``)."""
    return float(n) if name is None or name == 'boxcar' else float(np.sum(_window(name, n) ** 2))


def channel_spectra(frames, window='hann', n_fft=None):
    """
    One-sided spectra (n_mics, n_fft // 2 + 1) complex of the rows of ``frames`` (n_mics, n_samples).

    ``window`` is a ``scipy.signal.get_window`` name (``'hann'``, ``'boxcar'``, ...) or None for
    rectangular; ``n_fft`` >= n_samples zero-pads (default n_samples).  Computed once per packet and
    shared by all pairs.
    """
    x = np.asarray(frames, dtype=float)
    if x.ndim != 2:
        raise ValueError(f'frames must have shape (n_mics, n_samples), got {x.shape}')
    n = x.shape[1]
    if n < 2:
        raise ValueError(f'frames need at least 2 samples, got {n}')
    n_fft = n if n_fft is None else int(n_fft)
    if n_fft < n:
        raise ValueError(f'n_fft ({n_fft}) must be >= n_samples ({n})')
    if window is not None and window != 'boxcar':
        x = x * _window(window, n)
    return scipy.fft.rfft(x, n=n_fft, axis=1)


def advance_spectra(spectra, latencies, n_fft, sample_rate):
    """
    Return ``spectra`` (n_mics, n_freq) of ``channel_spectra`` with each row advanced by its latency.

    ``latencies`` (n_mics,) s, >= 0, the delay each channel's hardware adds; bin ``k`` of row ``m`` is
    multiplied by ``exp(j omega_k latencies[m])``, ``omega_k = 2 pi k sample_rate / n_fft``, which removes
    the delay (module docstring).  Rows with zero latency are returned unchanged (bit for bit).
    """
    spectra = np.asarray(spectra)
    latencies = np.asarray(latencies, dtype=float).reshape(-1)
    if latencies.size != spectra.shape[0]:
        raise ValueError(f'{latencies.size} latencies for {spectra.shape[0]} channels')
    if not np.all(np.isfinite(latencies)):
        raise ValueError(f'latencies must be finite, got {latencies.tolist()}')
    out = np.array(spectra, dtype=complex)
    rows = np.flatnonzero(latencies)
    if rows.size:
        omegas = bin_omegas(np.arange(spectra.shape[1]), n_fft, sample_rate)
        out[rows] *= np.exp(1j * np.outer(latencies[rows], omegas))
    return out


def phat_cross_spectra(spectra, pairs, bins, eps=DEFAULT_EPS, n_fft_is_odd=False, beta=1.0):
    """
    PHAT-weighted, normalised cross-spectra (n_pairs, n_used) complex on the used ``bins``.

    ``spectra`` (n_mics, n_freq) from ``channel_spectra``; ``pairs`` (n_pairs, 2) int rows (a, b).
    Entry ``C[p, i]`` is ``w X_b conj(X_a) / |X_b conj(X_a)|`` at bin ``bins[i]``, divided by the sum of
    the bin weights, so that ``E(tau) = Re sum_i C[p, i] exp(j omega_i tau)`` lies in [-1, 1].
    ``n_fft_is_odd`` tells whether the last bin is a proper (doubled) bin rather than Nyquist.
    ``beta`` < 1 is PHAT-beta: the weight is ``1 / |G|^beta`` and the normalisation is by
    ``sum_k w_k |G_k|^(1 - beta)``, so ``E`` stays in [-1, 1] (``beta = 1``: plain PHAT).
    """
    spectra = np.asarray(spectra)
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    bins = np.asarray(bins, dtype=np.intp)
    n_freq = spectra.shape[1]
    weights = np.full(bins.size, 2.0)
    # the last bin is Nyquist (it appears once in the two-sided sum) when n_fft is even
    if bins.size and bins[-1] == n_freq - 1 and not n_fft_is_odd:
        weights[-1] = 1.0
    weights /= weights.sum()
    # a band is a run of bins: a slice, not a copy
    consecutive = bins.size > 1 and bool(np.all(np.diff(bins) == 1))
    xs = spectra[:, bins[0]:bins[-1] + 1] if consecutive else spectra[:, bins]
    g = xs[pairs[:, 1]] * np.conj(xs[pairs[:, 0]])
    mag = np.abs(g)
    floor = eps * mag.max(axis=1, keepdims=True)
    # all-zero pair: floor 0 and g 0 -> keep 0 instead of 0 / 0
    floor[floor == 0] = 1.0
    np.maximum(mag, floor, out=mag)
    if beta == 1.0:
        g *= np.divide(weights, mag, out=mag)
        return g
    c = g * (weights[None, :] / mag ** beta)
    norm = np.sum(np.abs(c), axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return c / norm


def cross_power_spectra(spectra, pairs, bins, n_samples, window='hann'):
    """
    Un-whitened cross-power spectra (n_pairs, n_used) complex64 on the used ``bins``, in channel units^2.

    ``spectra`` (n_mics, n_freq) from ``channel_spectra`` of ``n_samples``-sample frames with ``window``;
    ``pairs`` (n_pairs, 2) int rows (a, b).  Entry ``P[p, i]`` is ``X_b conj(X_a)`` at bin ``bins[i]`` (the
    orientation of ``phat_cross_spectra``) times ``2 / (n_samples * sum(w^2))``, so that
    ``Re sum_i P[p, i] exp(j omega_i tau)`` is the band's cross-covariance of the two channels with b
    delayed by ``tau``: for one plane of sound reaching a at ``t_a`` and b at ``t_b``, the product of its
    two in-band RMS amplitudes at ``tau = t_b - t_a`` (one-sided bins count twice; a Nyquist bin's few
    percent of the band are not corrected).
    """
    spectra = np.asarray(spectra)
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    bins = np.asarray(bins, dtype=np.intp)
    consecutive = bins.size > 1 and bool(np.all(np.diff(bins) == 1))
    # single precision: a level is compared by factors of 2, and the products cost a tenth of complex128's
    # (28 pairs of 1024 bins: 38 against 490 us)
    xs = (spectra[:, bins[0]:bins[-1] + 1] if consecutive else spectra[:, bins]).astype(np.complex64)
    out = xs[pairs[:, 1]] * np.conj(xs[pairs[:, 0]])
    out *= np.float32(2.0 / (int(n_samples) * _window_power(window, int(n_samples))))
    return out


def bin_omegas(bins, n_fft, sample_rate):
    """Angular frequencies (n_used,) rad/s of the FFT ``bins`` for an ``n_fft``-point transform."""
    return 2.0 * np.pi * float(sample_rate) * np.asarray(bins, dtype=float) / int(n_fft)


def direct_energy(cross, omegas, delays, chunk=256):
    """
    Evaluate ``E(tau) = Re sum_i cross[i] exp(j omegas[i] tau)`` by the direct sum.

    ``cross`` (n_used,) complex, ``omegas`` (n_used,) rad/s, ``delays`` (n,) s; returns (n,) float.
    Costs n * n_used complex exponentials: this is the paper's per-cell baseline, used to check the
    fast paths, not in the pipeline.
    """
    delays = np.asarray(delays, dtype=float).ravel()
    out = np.empty(delays.size)
    for s in range(0, delays.size, chunk):
        ph = np.exp(1j * np.outer(delays[s:s + chunk], omegas))
        out[s:s + chunk] = (ph @ cross).real
    return out


class DelayTablePlan:
    """
    Exact evaluation of ``E`` on the regular table ``tau_m = tau0 + m * dt`` by a chirp-z transform.

    Parameters
    ----------
    bins : ndarray (n_used,) int
        Used FFT bins; must be consecutive (a band).
    n_fft : int
        FFT length of the spectra.
    sample_rate : float
        Hz.
    tau0 : float
        First delay in seconds.
    dt : float
        Delay step in seconds.
    n_delays : int
        Table length.

    The chirps and the FFT of the convolution kernel are precomputed, so ``evaluate`` costs one
    forward and one inverse FFT of length ``>= n_used + n_delays - 1`` per pair.

    """

    def __init__(self, bins, n_fft, sample_rate, tau0, dt, n_delays):
        bins = np.asarray(bins, dtype=np.intp)
        if bins.size == 0 or np.any(np.diff(bins) != 1):
            raise ValueError('DelayTablePlan needs a non-empty run of consecutive FFT bins')
        self.n_used = int(bins.size)
        self.n_delays = int(n_delays)
        self.tau0 = float(tau0)
        self.dt = float(dt)
        d_omega = 2.0 * np.pi * float(sample_rate) / int(n_fft)
        k0 = int(bins[0])
        phi = d_omega * self.dt
        k = np.arange(self.n_used, dtype=float)
        m = np.arange(self.n_delays, dtype=float)
        self._pre = np.exp(1j * (d_omega * self.tau0 * k + 0.5 * phi * k * k))
        self._post = np.exp(1j * (d_omega * k0 * (self.tau0 + m * self.dt) + 0.5 * phi * m * m))
        self.fft_len = scipy.fft.next_fast_len(self.n_used + self.n_delays - 1)
        kernel = np.zeros(self.fft_len, dtype=complex)
        kernel[:self.n_delays] = np.exp(-0.5j * phi * m * m)
        back = np.arange(1, self.n_used, dtype=float)
        kernel[self.fft_len - back.astype(np.intp)] = np.exp(-0.5j * phi * back * back)
        self._kernel_fft = scipy.fft.fft(kernel)

    @property
    def delays(self):
        """Return the table (n_delays,) in seconds."""
        return self.tau0 + self.dt * np.arange(self.n_delays)

    def evaluate(self, cross):
        """Energies (n_delays,) float (or (n, n_delays) for ``cross`` of shape (n, n_used))."""
        cross = np.asarray(cross)
        a = scipy.fft.fft(cross * self._pre, n=self.fft_len, axis=-1)
        conv = scipy.fft.ifft(a * self._kernel_fft, axis=-1)[..., :self.n_delays]
        return (conv * self._post).real


class PlanBatch:
    """
    Several pairs' ``DelayTablePlan`` evaluated together: ``[plans[p].evaluate(cross[p]) for p]``, batched.

    Pairs whose plans share an FFT length go through one forward and one inverse FFT of all their rows
    (numpy's FFT of a stack transforms each row as on its own, measured bit for bit in ``test_gcc_phat``),
    and their chirps and kernels are stacked once, when the batch is made (a batch lives as long as its
    plans: the likelihood keeps one per geometry): a packet then costs a few whole-array operations per
    FFT length, not a few per pair.  Without weights every entry is computed by the same operations as
    ``evaluate``, so the energies have its bits.  With weights the result is float32, and so is the
    arithmetic: the chirps, kernels and FFTs in complex64 (about 0.7 of the complex128 time), within a few
    float32 rounding steps of weighting ``evaluate``'s energies (``SINGLE_PRECISION_ULPS``).
    """

    def __init__(self, plans):
        self.plans = list(plans)
        groups = {}
        for p, plan in enumerate(self.plans):
            groups.setdefault(plan.fft_len, []).append(p)
        self._groups = []
        for fft_len, rows in groups.items():
            longest = max(self.plans[p].n_delays for p in rows)
            post = np.zeros((len(rows), longest), dtype=complex)   # zero beyond a pair's own table
            for r, p in enumerate(rows):
                post[r, :self.plans[p].n_delays] = self.plans[p]._post
            self._groups.append((fft_len, np.array(rows, dtype=np.intp),
                                 np.stack([self.plans[p]._pre for p in rows]),
                                 np.stack([self.plans[p]._kernel_fft for p in rows]), post))
        self._single = [(fft_len, rows, pre.astype(np.complex64), kernel.astype(np.complex64),
                         post.astype(np.complex64)) for fft_len, rows, pre, kernel, post in self._groups]

    def same_plans(self, plans):
        """Whether ``plans`` are this batch's plans (the same objects in the same order)."""
        return len(plans) == len(self.plans) and all(a is b for a, b in zip(plans, self.plans))

    def evaluate(self, cross, weights=None):
        """
        Energies of the pairs: list of (n_delays_p,) float arrays, ``cross`` (n_pairs, n_used) complex.

        With ``weights`` (n_pairs,) each pair's energies are multiplied by its weight and returned as
        float32, computed in single precision (class docstring).
        """
        out = [None] * len(self.plans)
        if weights is None:
            groups, dtype = self._groups, complex
        else:
            groups, dtype = self._single, np.complex64
            cross = np.asarray(cross).astype(np.complex64)
            scale = np.asarray(weights, dtype=np.float32)
        for fft_len, rows, pre, kernel, post in groups:
            # zero-padded in place and transformed in place: no copy of the rows between the steps
            padded = np.zeros((rows.size, fft_len), dtype=dtype)
            np.multiply(cross[rows], pre, out=padded[:, :pre.shape[1]])
            a = scipy.fft.fft(padded, axis=-1, overwrite_x=True)
            a *= kernel
            conv = scipy.fft.ifft(a, axis=-1, overwrite_x=True)
            energies = (conv[:, :post.shape[1]] * post).real
            if weights is not None:
                energies = np.multiply(energies, scale[rows][:, None])     # contiguous float32
            for r, p in enumerate(rows):
                out[p] = energies[r, :self.plans[p].n_delays]
        return out


def evaluate_plans(plans, cross):
    """
    Energies of several pairs, each on its own plan: ``[plans[p].evaluate(cross[p]) for p]``, batched.

    ``plans`` list of ``DelayTablePlan``; ``cross`` (n_pairs, n_used) complex; returns the list of
    (n_delays_p,) float arrays (``PlanBatch``, made for this call).
    """
    return PlanBatch(plans).evaluate(cross)


def _check_pair_inputs(frames, sample_rate, pairs):
    frames = np.asarray(frames, dtype=float)
    if frames.ndim != 2:
        raise ValueError(f'frames must have shape (n_mics, n_samples), got {frames.shape}')
    sample_rate = float(sample_rate)
    if not np.isfinite(sample_rate) or sample_rate <= 0:
        raise ValueError(f'sample_rate must be positive, got {sample_rate}')
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= frames.shape[0]):
        raise ValueError(f'pair indices must lie in [0, {frames.shape[0]}), got {pairs.tolist()}')
    if np.any(pairs[:, 0] == pairs[:, 1]):
        raise ValueError('a pair must join two different microphones')
    return frames, sample_rate, pairs


def gcc_phat_pairs(frames, sample_rate, pairs, max_delays, n_delays=DEFAULT_N_DELAYS, band=None,
                   window='hann', eps=DEFAULT_EPS, beta=1.0):
    """
    GCC-PHAT energy of every microphone pair on its own regular delay table.

    Parameters
    ----------
    frames : ndarray (n_mics, n_samples)
        One packet, one row per microphone.
    sample_rate : float
        Hz.
    pairs : ndarray (n_pairs, 2) int
        Rows (a, b) of microphone indices into ``frames``.
    max_delays : ndarray (n_pairs,)
        Half-range of each pair's table in seconds, normally ``|a - b| / c``.
    n_delays : int
        Delays per pair (default 2000).
    band : (float, float) or None
        Frequency band (low, high) in Hz; None for all bins above DC.
    window : str or None
        Analysis window (``scipy.signal.get_window`` name), default Hann.
    eps : float
        Relative magnitude floor of the PHAT weight.
    beta : float
        PHAT exponent (1 = PHAT; see ``phat_cross_spectra``).

    Returns
    -------
    energies : ndarray (n_pairs, n_delays)
        ``E`` in [-1, 1]; peaks at ``t_b - t_a``.
    delays : ndarray (n_pairs, n_delays)
        Seconds, ``delays[p] = delay_table(max_delays[p], n_delays)``.

    """
    frames, sample_rate, pairs = _check_pair_inputs(frames, sample_rate, pairs)
    max_delays = np.asarray(max_delays, dtype=float).reshape(-1)
    if max_delays.size != pairs.shape[0]:
        raise ValueError(f'{max_delays.size} max_delays for {pairs.shape[0]} pairs')
    n_fft = frames.shape[1]
    bins = band_bins(n_fft, sample_rate, band)
    cross = phat_cross_spectra(channel_spectra(frames, window), pairs, bins, eps, n_fft % 2 == 1, beta)
    energies = np.empty((pairs.shape[0], int(n_delays)))
    delays = np.empty_like(energies)
    for p in range(pairs.shape[0]):
        table = delay_table(max_delays[p], n_delays)
        plan = DelayTablePlan(bins, n_fft, sample_rate, table[0], table[1] - table[0], table.size)
        energies[p] = plan.evaluate(cross[p])
        delays[p] = table
    return energies, delays


def gcc_phat(x_a, x_b, sample_rate, delays, band=None, window='hann', eps=DEFAULT_EPS, beta=1.0):
    """
    GCC-PHAT energy (n_delays,) of signals ``x_a``, ``x_b`` (n_samples,) at ``delays`` (n_delays,) s.

    Regularly spaced ``delays`` use the exact chirp-z evaluation, any other set the direct sum;
    ``beta`` is the PHAT exponent (1 = PHAT).
    The peak lies at ``t_b - t_a`` (seconds by which ``x_b`` lags ``x_a``).
    """
    x_a = np.asarray(x_a, dtype=float).ravel()
    x_b = np.asarray(x_b, dtype=float).ravel()
    if x_a.shape != x_b.shape:
        raise ValueError(f'x_a and x_b must have the same length, got {x_a.size} and {x_b.size}')
    frames, sample_rate, pairs = _check_pair_inputs(np.stack([x_a, x_b]), sample_rate, [[0, 1]])
    delays = np.asarray(delays, dtype=float).ravel()
    n_fft = frames.shape[1]
    bins = band_bins(n_fft, sample_rate, band)
    cross = phat_cross_spectra(channel_spectra(frames, window), pairs, bins, eps, n_fft % 2 == 1, beta)[0]
    steps = np.diff(delays)
    if delays.size >= 2 and np.allclose(steps, steps[0], rtol=1e-9, atol=1e-15) and steps[0] > 0:
        plan = DelayTablePlan(bins, n_fft, sample_rate, delays[0], steps[0], delays.size)
        return plan.evaluate(cross)
    return direct_energy(cross, bin_omegas(bins, n_fft, sample_rate), delays)
