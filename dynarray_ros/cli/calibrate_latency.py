# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
r"""
``calibrate_latency``: each microphone channel's fixed delay from a recording of a source at a known place.

A plain command-line tool (no ROS needed)::

    calibrate_latency recording.wav --array-file array.yaml --source 0.30 0.0 1.0 \\
        --positions wireless.yaml [--mic wireless_b 1.2 -0.4 0.9] [--reference robot_left]

Play broadband sound (white noise, speech) from a loudspeaker at ``--source`` (x y z, m, base frame),
with every wireless microphone placed at a measured position, and record all channels.  The recording
is a WAV file or a ``.npy`` array (n_samples, n_columns) whose column ``k`` is the capture device's
channel ``k`` (the array file's ``channel``), at the array file's sample rate.  Robot microphones take
their positions from the array file; the others from ``--positions`` (a YAML mapping ``name: [x, y, z]``
in the base frame) or ``--mic NAME X Y Z``; microphones without a position are left out.  The method
is `acoustics.latency_calibration` (GCC-PHAT delay against the reference minus the geometric delay,
median over packets).  Prints each latency with its spread and the ``latency:`` lines to paste into the
array file's microphones; the exit code is non-zero on failure.
"""

import argparse
from pathlib import Path
import sys

import numpy as np
import scipy.io.wavfile
import yaml

from dynarray_ros.acoustics.latency_calibration import DEFAULT_MAX_LATENCY_S, estimate_latencies
from dynarray_ros.core.array_config import ArrayConfigError, load_array_config, MAX_LATENCY_S


class LatencyInputError(ValueError):
    """A recording, position file or argument that cannot be used; the message says why."""


def read_recording(path, n_channels):
    """
    Read a WAV or ``.npy`` recording as ``(channels (n_columns, n_samples) float, sample rate Hz or None)``.

    A ``.npy`` array has no sample rate (None).  Raises `LatencyInputError` when it cannot be read or has
    fewer than ``n_channels`` columns.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == '.npy':
            rate, data = None, np.load(path, allow_pickle=False)
        else:
            rate, data = scipy.io.wavfile.read(path)
    except (OSError, ValueError) as exc:
        raise LatencyInputError(f'{path}: cannot read the recording: {exc}') from None
    data = np.asarray(data)
    if data.ndim == 1:
        data = data[:, None]
    if data.ndim != 2 or data.shape[1] < n_channels:
        raise LatencyInputError(f'{path}: needs shape (n_samples, >= {n_channels} channels), '
                                f'got {data.shape}')
    return data.T.astype(float), (None if rate is None else float(rate))


def read_positions(path, mics):
    """Return positions ``{name: (3,) m}`` from a YAML mapping ``name: [x, y, z]`` of names in ``mics``."""
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as exc:
        raise LatencyInputError(f'{path}: cannot read the positions: {exc}') from None
    if not isinstance(doc, dict):
        raise LatencyInputError(f'{path}: must be a mapping name: [x, y, z]')
    return {name: _position(name, value, mics, str(path)) for name, value in doc.items()}


def _position(name, value, mics, where):
    if name not in mics:
        raise LatencyInputError(f'{where}: {name!r} is not a microphone of the array file')
    try:
        p = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise LatencyInputError(f'{where}: {name}: must be [x, y, z] in m, got {value!r}') from None
    if not np.all(np.isfinite(p)):
        raise LatencyInputError(f'{where}: {name}: must be finite, got {value!r}')
    return p


def _parser():
    ap = argparse.ArgumentParser(prog='calibrate_latency', description=__doc__.split('\n\n')[0].strip())
    ap.add_argument('recording', help='WAV or .npy recording, column k = device channel k')
    ap.add_argument('--array-file', default='', help='array description YAML (default: the installed one)')
    ap.add_argument('--source', nargs=3, type=float, required=True, metavar=('X', 'Y', 'Z'),
                    help='source (loudspeaker) position in the base frame, m')
    ap.add_argument('--positions', help='YAML mapping name: [x, y, z] (base frame, m) of other microphones')
    ap.add_argument('--mic', nargs=4, action='append', default=[], metavar=('NAME', 'X', 'Y', 'Z'),
                    help='position of one microphone in the base frame, m (repeatable)')
    ap.add_argument('--reference', help='reference microphone (default: the first robot microphone without '
                                        'latency in the array file)')
    ap.add_argument('--max-latency', type=float, default=DEFAULT_MAX_LATENCY_S,
                    help=f'largest latency searched, s (default {DEFAULT_MAX_LATENCY_S:g})')
    return ap


def _positions(args, config):
    mics = {m.name: m for m in config.microphones}
    known = {m.name: m.position for m in config.microphones if m.mount == 'robot'}
    if args.positions:
        known.update(read_positions(args.positions, mics))
    for name, *xyz in args.mic:
        known[name] = _position(name, xyz, mics, '--mic')
    return known


def _reference(args, config, positions):
    if args.reference:
        if args.reference not in positions:
            raise LatencyInputError(f'--reference {args.reference!r} has no position')
        return args.reference
    for m in config.microphones:
        if m.mount == 'robot' and m.latency == 0:
            return m.name
    raise LatencyInputError('no robot microphone without latency: name the reference with --reference')


def _report(estimates, reference, config):
    print(f'reference: {reference} (latency {config.microphone(reference).latency * 1e3:g} ms)')
    print(f'{"microphone":<20} {"latency ms":>11} {"spread ms":>10} {"packets":>8}')
    for e in estimates.values():
        print(f'{e.name:<20} {e.latency * 1e3:11.4f} {e.spread * 1e3:10.4f} {e.n_packets:8d}')
    print('# paste into the array file (microphones[...].latency, s):')
    for e in estimates.values():
        if not np.isfinite(e.latency):
            print(f'# {e.name}: no usable packet (is the source loud and broadband enough?)')
            continue
        # a small negative value is the noise of a channel without latency (or a reference with one)
        value = min(max(e.latency, 0.0), MAX_LATENCY_S)
        print(f'{e.name}: {{latency: {value:.6f}}}   # spread {e.spread * 1e3:.4f} ms, {e.n_packets} packets')


def main(argv=None):
    """Entry point: estimate and print the latencies; returns the exit code (0 on success)."""
    args = _parser().parse_args(argv)
    try:
        config = load_array_config(args.array_file or None)
        positions = _positions(args, config)
        reference = _reference(args, config, positions)
        data, rate = read_recording(args.recording, config.n_channels)
        if rate is not None and abs(rate - config.sample_rate) > 1e-6:
            raise LatencyInputError(f'{args.recording}: recorded at {rate:g} Hz, the array file says '
                                    f'{config.sample_rate:g} Hz')
        used = [m for m in config.microphones if m.name in positions]
        skipped = [m.name for m in config.microphones if m.name not in positions]
        if skipped:
            print(f'left out (no position): {", ".join(skipped)}')
        estimates = estimate_latencies(data[[m.channel for m in used]], config.sample_rate,
                                       [m.name for m in used], np.array([positions[m.name] for m in used]),
                                       np.array(args.source), reference, config.speed_of_sound,
                                       config.packet_samples, args.max_latency, config.latencies)
    except (ArrayConfigError, LatencyInputError, ValueError) as exc:
        print(f'calibrate_latency: {exc}', file=sys.stderr)
        return 2
    _report(estimates, reference, config)
    return 0


if __name__ == '__main__':
    sys.exit(main())
