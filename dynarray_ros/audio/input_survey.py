# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Bring-up checks of the PortAudio input without ROS: the list of input devices, and a short recording.

sounddevice is imported only here, when a check runs, as in
:class:`~dynarray_ros.audio.portaudio_input.PortAudioInput`.
"""

import argparse
import sys
from typing import List, Optional

import numpy as np

from dynarray_ros.audio.capture_settings import parse_device
from dynarray_ros.audio.channel_levels import channel_levels, format_levels
from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.core.text_table import text_table

# the recording --levels makes unless told otherwise, s: long enough for a spoken sentence per microphone
DEFAULT_SECONDS = 3.0
# the columns of format_devices
DEVICE_COLUMNS = (('index', 5, '>'), ('name', 40, '<'), ('host API', 12, '<'), ('inputs', 6, '>'),
                  ('rate (Hz)', 9, '>'))


def input_devices() -> List[dict]:
    """
    Return the PortAudio devices that have input channels.

    Each a dict: ``index``, ``name``, ``hostapi`` (host API name), ``max_input_channels``,
    ``default_samplerate`` (Hz).
    """
    import sounddevice as sd
    apis = sd.query_hostapis()
    devices = []
    for index, dev in enumerate(sd.query_devices()):
        if dev['max_input_channels'] > 0:
            devices.append({'index': index, 'name': dev['name'], 'hostapi': apis[dev['hostapi']]['name'],
                            'max_input_channels': int(dev['max_input_channels']),
                            'default_samplerate': float(dev['default_samplerate'])})
    return devices


def format_devices(devices: List[dict]) -> str:
    """Return the input devices as a text table, one line per device."""
    rows = [(str(d['index']), d['name'], d['hostapi'], str(d['max_input_channels']),
             f"{d['default_samplerate']:.0f}") for d in devices]
    return text_table(DEVICE_COLUMNS, rows)


def record(device, channels: int, sample_rate: float, seconds: float) -> np.ndarray:
    """
    Record ``seconds`` from ``device`` (as :func:`~dynarray_ros.audio.capture_settings.parse_device`).

    Returns float32 samples, shape (n_samples, channels), full scale 1.
    """
    import sounddevice as sd
    frames = sd.rec(int(round(seconds * sample_rate)), samplerate=sample_rate, channels=int(channels),
                    dtype='float32', device=device)
    sd.wait()
    return frames


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='audio_capture', description='Bring-up checks of the input '
                                     'device, without ROS (without these options the node starts).')
    parser.add_argument('--list-devices', action='store_true', help='print the PortAudio input devices')
    parser.add_argument('--levels', action='store_true',
                        help='record and print each microphone\'s RMS/peak level (dBFS) and flags')
    parser.add_argument('--seconds', type=float, default=DEFAULT_SECONDS, help='recording length, s')
    parser.add_argument('--device', default='', help='index or name substring; empty = default input')
    parser.add_argument('--array-file', default=None, help='array YAML; default the installed one')
    parser.add_argument('--channels', type=int, default=0,
                        help='channels to open; 0 = as many as the array file needs')
    return parser


def run_check(argv: List[str]) -> Optional[int]:
    """
    Run ``--list-devices`` or ``--levels`` if ``argv`` (command-line arguments) asks for one.

    Returns the exit status (0 done, 1 a device error, 2 bad arguments or array file), or None when
    ``argv`` asks for neither and the node should start.
    """
    if not {'--list-devices', '--levels'} & set(argv):
        return None
    args = _parser().parse_args(argv)
    try:
        if args.list_devices:
            print(format_devices(input_devices()))
        if args.levels:
            config = load_array_config(args.array_file)
            if args.seconds <= 0:
                raise ValueError(f'--seconds must be > 0, got {args.seconds}')
            frames = record(parse_device(args.device), max(args.channels, config.n_channels),
                            config.sample_rate, args.seconds)
            mics = [(m.name, m.channel) for m in config.microphones]
            print(format_levels(channel_levels(frames, mics)))
    except ValueError as exc:
        print(f'audio_capture: {exc}', file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: B902 - PortAudio/sounddevice raise assorted types
        print(f'audio_capture: input device error: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 1
    return 0
