# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A receiver's latency in simulation: channels delayed by a fixed, possibly fractional, number of samples.

Each delayed row is the windowed-sinc interpolation of ``simulation.fractional_delay`` (the same
interpolator the simulator uses for propagation), so an integer-sample latency is an exact shift.  The
samples before the recording started are taken as silence: the first ``latency * sample_rate +
SINC_HALF_WIDTH`` output samples are incomplete, so render that much more in front and drop it.
"""

import numpy as np

from dynarray_ros.simulation.fractional_delay import fractional_delay_taps, SINC_HALF_WIDTH


def delay_rows(frames, latencies, sample_rate):
    """
    Return ``frames`` (n_rows, n_samples) with row ``i`` delayed by ``latencies[i]`` s (>= 0).

    Output sample ``t`` of a row is the input at ``t - latencies[i] * sample_rate`` samples (windowed-sinc
    interpolated; silence before sample 0).
    """
    x = np.asarray(frames, dtype=float)
    latencies = np.asarray(latencies, dtype=float).reshape(-1)
    if x.ndim != 2 or latencies.size != x.shape[0]:
        raise ValueError(f'need one latency per row of frames {x.shape}, got {latencies.size}')
    if not np.all(np.isfinite(latencies)) or np.any(latencies < 0):
        raise ValueError(f'latencies must be finite and >= 0 s, got {latencies.tolist()}')
    n = x.shape[1]
    out = np.zeros_like(x)
    for i, d in enumerate(latencies * float(sample_rate)):
        k = int(np.floor(d))
        taps = fractional_delay_taps([d - k])[0]
        full = np.convolve(x[i], taps)
        # taps[j] weighs input sample t - k - j + SINC_HALF_WIDTH - 1: full[t - k + SINC_HALF_WIDTH - 1]
        first = max(0, k - SINC_HALF_WIDTH + 1)
        src = np.arange(first, n) - k + SINC_HALF_WIDTH - 1
        keep = src < full.size
        out[i, first:][keep] = full[src[keep]]
    return out
