# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Stream inclusion: which microphones (and which microphone pairs) a packet may use.

A measurement uses exactly the microphones whose positions are known at the packet's time (the
caller passes the known set for that stamp); with fewer than two there is no measurement and the
packet is skipped, never guessed.  Two microphones at (almost) the same place form a degenerate
pair (zero baseline, no delay information): such pairs are dropped and reported.
"""

import math

import numpy as np

# pairs closer than this (m) are degenerate: their delay range is below a micro-second
DEFAULT_MIN_SEPARATION = 1e-3


def select_streams(channel_names, known, exclude=()):
    """
    Channels of a packet that have a known microphone position.

    Parameters
    ----------
    channel_names : list[str]
        Names of the packet's channels, in channel order (must be unique).
    known : dict[str, KnownMicrophone]
        Microphones whose positions are known at the packet's stamp.
    exclude : iterable of str
        Channel names not to use (e.g. channels with NaN samples).

    Returns
    -------
    None when fewer than two channels qualify, else a tuple
    ``(channel_indices (k,) int, mic_ids list[str], positions (k, 3), sigmas (k,))`` in packet order.
    A known microphone with a non-finite position does not qualify.

    """
    names = list(channel_names)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f'packet channel names are not unique: {dup}')
    excluded = set(exclude)
    idx, ids, pos, sig = [], [], [], []
    for i, name in enumerate(names):
        mic = known.get(name)
        if mic is None or name in excluded:
            continue
        # three scalars: math.isfinite on each is several times cheaper than a numpy call per microphone
        if not all(map(math.isfinite, mic.position)) or not math.isfinite(mic.sigma):
            continue
        idx.append(i)
        ids.append(name)
        pos.append(mic.position)
        sig.append(mic.sigma)
    if len(idx) < 2:
        return None
    return np.asarray(idx, dtype=np.intp), ids, np.asarray(pos, dtype=float), np.asarray(sig, dtype=float)


def microphone_pairs(mic_ids, positions, min_separation=DEFAULT_MIN_SEPARATION):
    """
    All pairs (a < b) of microphones that are at least ``min_separation`` metres apart.

    ``positions`` (n_mics, 3) in metres.  Returns ``(pairs (n_pairs, 2) int, dropped)`` where
    ``dropped`` lists ``(id_a, id_b, distance_m)`` of the degenerate pairs that were left out.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    if len(mic_ids) != positions.shape[0]:
        raise ValueError(f'{len(mic_ids)} microphone ids for {positions.shape[0]} positions')
    points = positions.tolist()        # plain floats: math.dist per pair costs a fraction of a numpy call
    pairs, dropped = [], []
    for a in range(len(points)):
        for b in range(a + 1, len(points)):
            dist = math.dist(points[a], points[b])
            if dist < min_separation:
                dropped.append((mic_ids[a], mic_ids[b], dist))
            else:
                pairs.append((a, b))
    return np.asarray(pairs, dtype=np.intp).reshape(-1, 2), dropped
