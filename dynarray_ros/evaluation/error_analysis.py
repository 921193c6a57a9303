# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
How accurately must microphones be located? The paper's section III.B.1 analysis (its Figure 3).

A pair of microphones ``d`` metres apart hears a far-field source at the angle of incidence ``theta``
(from the array normal) with the time difference ``tau = d sin(theta) / c``; the angle is recovered as
``theta_hat = arcsin(c tau / d_hat)`` from the *believed* baseline ``d_hat``.  With the position error
split evenly between the two microphones along the array axis (each moved by ``e / 2``; moving both the
same way is a translation, which leaves a far-field TDOA unchanged), the believed baseline is
``d_hat = d + e`` and

    sin(theta_hat) = d sin(theta) / (d + e),      clipped to [-1, 1] as a TDOA search over [-d/c, d/c] is.

For an allowed angle error ``delta`` (the paper: 5 deg) the largest acceptable inter-microphone error is
the smaller of the two signs of ``e``:

    shortening (e < 0):  |e| = d (1 - sin(theta) / sin(theta + delta))     if theta + delta < 90 deg,
                         unlimited otherwise (the estimate saturates at 90 deg, within delta);
    lengthening (e > 0):  e  = d (sin(theta) / sin(theta - delta) - 1)      if theta > delta,
                         unlimited otherwise (the estimate cannot fall below 0 deg).

So the tolerance scales with the baseline ``d`` and shrinks steeply towards the array axis: at 90 deg it
is ``d (1 / cos(delta) - 1)`` = 1.1 mm for 0.3 m and 7.6 mm for 2 m (a 1 cm error on a 0.3 m pair gives
14.6 deg, the paper's introduction example).

:func:`simulated_angle_error` checks this through the core: it renders a far-field source with
``acoustic_simulator`` at the true microphone positions, measures the delay with ``gcc_phat`` over the
delay range of the *believed* pair (as ``spatial_likelihood`` does) and inverts it with the believed
baseline.
"""

import math

import numpy as np

DEFAULT_ALLOWED_ERROR_RAD = math.radians(5.0)


def angle_estimate(theta, baseline, error):
    """
    Far-field angle (rad) recovered with a believed baseline ``baseline + error``.

    Parameters
    ----------
    theta : float or ndarray
        True angle of incidence from the array normal, rad, in [0, pi/2].
    baseline : float or ndarray
        True microphone separation ``d``, m (> 0).
    error : float or ndarray
        Inter-microphone position error along the axis, m (> -baseline): positive = believed farther apart.

    Returns
    -------
    theta_hat : float or ndarray
        rad, in [0, pi/2] (arcsin argument clipped, as a bounded delay search would).

    """
    theta, d, e = (np.asarray(v, dtype=float) for v in (theta, baseline, error))
    if np.any(d <= 0):
        raise ValueError('baseline must be > 0 m')
    if np.any(d + e <= 0):
        raise ValueError('error must be > -baseline (the believed baseline must stay positive)')
    return np.arcsin(np.clip(d * np.sin(theta) / (d + e), -1.0, 1.0))


def max_position_error(theta, baseline, allowed=DEFAULT_ALLOWED_ERROR_RAD):
    """
    Largest inter-microphone position error (m) that keeps the far-field angle error within ``allowed``.

    The error is split evenly between the microphones along the array axis (see the module docstring);
    each microphone may be off by half of the returned value.

    Parameters
    ----------
    theta : float or ndarray
        Angle of incidence from the array normal, rad, in [0, pi/2].
    baseline : float or ndarray
        Microphone separation, m (> 0); broadcast against ``theta``.
    allowed : float
        Acceptable angle error, rad, in (0, pi/4).

    Returns
    -------
    e_max : ndarray
        m.  For ``theta <= allowed`` only a shortening that shrinks the believed baseline to nearly zero
        reaches ``allowed`` (``e_max -> baseline`` as ``theta -> 0``).

    """
    theta = np.asarray(theta, dtype=float)
    d = np.asarray(baseline, dtype=float)
    allowed = float(allowed)
    if not 0.0 < allowed < math.pi / 4:
        raise ValueError(f'allowed angle error must be in (0, pi/4) rad, got {allowed}')
    if np.any(d <= 0):
        raise ValueError('baseline must be > 0 m')
    if np.any((theta < 0) | (theta > math.pi / 2 + 1e-12)):
        raise ValueError('theta must lie in [0, pi/2] rad')
    theta, d = np.broadcast_arrays(theta, d)
    s = np.sin(theta)
    with np.errstate(divide='ignore', invalid='ignore'):
        shorten = np.where(theta + allowed < math.pi / 2, d * (1.0 - s / np.sin(theta + allowed)), np.inf)
        lengthen = np.where(theta > allowed, d * (s / np.sin(theta - allowed) - 1.0), np.inf)
    return np.minimum(shorten, lengthen)


def angle_error(theta, baseline, error):
    """Absolute far-field angle error (rad) caused by an inter-microphone error ``error`` (m)."""
    return np.abs(angle_estimate(theta, baseline, error) - np.asarray(theta, dtype=float))


def simulated_angle_error(theta, baseline, error, sample_rate=11025.0, n_samples=2048, distance=30.0,
                          speed_of_sound=343.0, snr_db=30.0, seed=0, source_kind='radio', n_delays=2000):
    """
    Measure the angle error of a perturbed pair through the core acoustic simulator and GCC-PHAT.

    A source ``distance`` m away at angle ``theta`` from the normal of a pair ``baseline`` m apart (free
    field, white sensor noise at ``snr_db``) is rendered at the true microphone positions; the believed
    microphones are each moved ``error / 2`` outwards along the axis (inwards for a negative ``error``).
    The delay is the GCC-PHAT peak over the believed pair's range ``[-d_hat / c, d_hat / c]`` (2000+
    delays, as ``spatial_likelihood`` builds its tables), and the angle is ``arcsin(c tau / d_hat)``.

    Parameters
    ----------
    theta : float
        rad, in [0, pi/2].
    baseline : float
        m.
    error : float
        Inter-microphone error, m.
    sample_rate : float
        Hz.
    n_samples : int
        Samples analysed (one packet).
    distance : float
        Source distance from the pair's centre, m (far field: distance >> baseline).
    speed_of_sound : float
        m/s.
    snr_db : float
        Source over sensor-noise power at the microphones, dB.
    seed : int
        Randomness of the signal and noise.
    source_kind : str
        ``source_signals.source_signal`` kind.
    n_delays : int
        Delay-table length (2000: the paper's and the core's default).

    Returns
    -------
    (measured_error, predicted_error) : (float, float)
        rad; ``predicted_error`` is :func:`angle_error` of the same geometry.

    """
    from dynarray_ros.acoustics.gcc_phat import gcc_phat_pairs
    from dynarray_ros.simulation.acoustic_simulator import AcousticScene
    from dynarray_ros.simulation.source_signals import source_signal

    d, e = float(baseline), float(error)
    if d + e <= 0:
        raise ValueError('error must be > -baseline')
    axis = np.array([1.0, 0.0, 0.0])
    true = np.array([-0.5 * d * axis, 0.5 * d * axis])
    # theta from the normal (+y) towards microphone 1 (+x): microphone 1 hears it first
    src = distance * np.array([math.sin(theta), math.cos(theta), 0.0])
    rng = np.random.default_rng(seed)
    sig = source_signal(source_kind, (n_samples + 4096) / sample_rate, sample_rate, rng)
    # sensor noise relative to the source power at the microphones (1/r^2 from the 0 dB reference at 1 m)
    noise_db = -20.0 * math.log10(distance) - float(snr_db)
    scene = AcousticScene(None, src, sample_rate, sig, sensor_noise_db=noise_db,
                          speed_of_sound=speed_of_sound, seed=seed)
    frames = scene.render(true, 0.2, int(n_samples))
    d_hat = d + e
    energies, delays = gcc_phat_pairs(frames, sample_rate, np.array([[0, 1]]),
                                      np.array([d_hat / speed_of_sound]), n_delays=int(n_delays))
    tau = float(delays[0, int(np.argmax(energies[0]))])   # t_1 - t_0: negative, microphone 1 is nearer
    measured = math.asin(min(1.0, max(-1.0, -tau * speed_of_sound / d_hat)))
    return abs(measured - theta), float(angle_error(theta, d, e))


def figure3(path, baselines=(0.3, 0.5, 1.0, 2.0, 3.0), angles_deg=(15, 30, 45, 60, 75, 85, 90),
            allowed=DEFAULT_ALLOWED_ERROR_RAD, simulated=None):
    """
    Plot Figure 3 to a PNG.

    Left: maximum acceptable inter-microphone error vs angle (one curve per baseline), with simulated
    check points when given; right: the same vs baseline (one curve per angle, the paper's layout).

    Parameters
    ----------
    path : str or Path
        Output PNG.
    baselines : sequence of float
        m, one curve each in the left panel.
    angles_deg : sequence of float
        Degrees, one curve each in the right panel.
    allowed : float
        rad.
    simulated : list of dict or None
        Rows with 'theta_deg', 'baseline_m', 'simulated_max_error_m' (from :func:`simulated_max_error`),
        drawn as markers on the left panel.

    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    th = np.radians(np.linspace(0.5, 90.0, 720))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for i, d in enumerate(baselines):
        e = max_position_error(th, d, allowed)
        ax1.semilogy(np.degrees(th), np.where(np.isfinite(e), e, np.nan) * 100, color=colors[i % 10],
                     label=f'd = {d:g} m')
        for row in simulated or ():
            if abs(row['baseline_m'] - d) < 1e-9 and math.isfinite(row['simulated_max_error_m']):
                ax1.plot(row['theta_deg'], row['simulated_max_error_m'] * 100, 'o', mfc='none',
                         color=colors[i % 10])
    ax1.axhline(1.0, color='k', lw=0.6, ls=':')
    ax1.set_xlabel('angle of incidence from the array normal (deg)')
    ax1.set_ylabel('max. inter-microphone error (cm)')
    ax1.set_title(f'{math.degrees(allowed):g} deg allowed (o: simulated, core GCC-PHAT)')
    ax1.legend(fontsize=8)
    ax1.grid(True, which='both', alpha=0.3)
    dd = np.linspace(0.1, 3.0, 300)
    for i, a in enumerate(angles_deg):
        e = max_position_error(math.radians(a), dd, allowed)
        if np.all(~np.isfinite(e)):
            continue
        ax2.plot(dd, e * 100, color=colors[i % 10], label=f'{a:g} deg')
    ax2.set_xlabel('baseline d (m)')
    ax2.set_ylabel('max. inter-microphone error (cm)')
    ax2.set_ylim(0, 20)
    ax2.set_title('per angle of incidence (paper layout)')
    ax2.legend(fontsize=8)
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)
    plt.close(fig)


def simulated_max_error(theta, baseline, allowed=DEFAULT_ALLOWED_ERROR_RAD, seed=0, n_bisect=14, **options):
    """
    Smallest inter-microphone error (m, either sign) whose simulated angle error reaches ``allowed``.

    Bisects the error magnitude separately for a lengthened (up to ``baseline``) and a shortened (up to
    ``0.95 * baseline``) believed baseline using :func:`simulated_angle_error`; returns ``inf`` when
    neither sign reaches ``allowed`` within that range.

    Returns
    -------
    float
        m.

    """
    best = math.inf
    for sign, limit in ((1.0, 1.0), (-1.0, 0.95)):
        lo, hi = 0.0, limit * float(baseline)
        if simulated_angle_error(theta, baseline, sign * hi, seed=seed, **options)[0] < allowed:
            continue
        for _ in range(int(n_bisect)):
            mid = 0.5 * (lo + hi)
            if simulated_angle_error(theta, baseline, sign * mid, seed=seed, **options)[0] >= allowed:
                hi = mid
            else:
                lo = mid
        best = min(best, hi)
    return best
