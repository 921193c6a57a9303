# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What an audio capture is asked to do: device, format, clock and reconnection settings, checked.

:class:`CaptureSettings` holds the numeric tunables (each a ROS parameter of ``audio_capture`` with the
same name); :func:`parse_device` and :func:`parse_latency` read the two settings PortAudio takes as
either a number or a word; :func:`capture_format` completes the format from the array file.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple, Union

import numpy as np

from dynarray_ros.core.tunables import check_settings, tunable

# a device counts as lost after at least this long without blocks (s): callbacks arrive in bursts
MIN_DEVICE_TIMEOUT_S = 1.0
# ... and after at least this many packet durations, so a long packet is never declared lost while due
DEVICE_TIMEOUT_PACKETS = 4


class CaptureSettingError(ValueError):
    """A capture setting that cannot be used; the message names it and says why."""


@dataclass(frozen=True)
class CaptureSettings:
    """Numeric capture settings; 0 for ``channels``/``sample_rate``/``packet_samples``: the array file's."""

    channels: int = tunable(0, 'channels to open; 0 = highest microphone channel of the array file + 1',
                            lo=0, hi=256)
    sample_rate: float = tunable(0.0, 'sample rate; 0 = the array file sample_rate', 'Hz', lo=0.0,
                                 hi=384000.0)
    packet_samples: int = tunable(0, 'samples per packet (PortAudio blocksize); 0 = the array file '
                                     'packet_samples', lo=0, hi=1 << 20)
    queue_size: int = tunable(64, 'blocks buffered between the audio callback and the publisher', lo=2,
                              hi=100000)
    clock_warmup_packets: int = tunable(8, 'packets whose ADC times place the stamp anchor at start', lo=1,
                                        hi=1000)
    clock_tolerance: float = tunable(0.25, 'stamp-vs-ADC error tolerated before slewing (running median)',
                                     's', lo=0.0, hi=10.0)
    clock_history: int = tunable(64, 'packets in the running median of the stamp-vs-ADC error', lo=1,
                                 hi=100000)
    clock_step: float = tunable(1.0, 'stamp-vs-ADC error beyond which the anchor is re-placed', 's',
                                lo=0.001, hi=100.0)
    clock_max_slew_ppm: float = tunable(500.0, 'largest anchor correction per packet (ppm of its duration)',
                                        lo=0.0, hi=100000.0)
    device_timeout: float = tunable(0.0, 'time without blocks before the device counts as lost; '
                                         '0 = max(1 s, 4 packets)', 's', lo=0.0, hi=3600.0)
    device_start_timeout: float = tunable(5.0, 'time allowed for the first block after opening '
                                               '(PulseAudio start-up)', 's', lo=0.0, hi=3600.0)
    retry_initial: float = tunable(0.5, 'wait before the first re-open attempt', 's', lo=0.01, hi=3600.0)
    retry_max: float = tunable(10.0, 'longest wait between re-open attempts', 's', lo=0.01, hi=3600.0)

    def __post_init__(self):
        """Check every field against its declaration, then the clock and retry relations."""
        check_settings(self)
        if self.clock_tolerance >= self.clock_step:
            raise CaptureSettingError(f'clock_tolerance ({self.clock_tolerance} s) must be below clock_step '
                                      f'({self.clock_step} s)')
        if self.retry_initial > self.retry_max:
            raise CaptureSettingError(f'retry_initial ({self.retry_initial} s) exceeds retry_max '
                                      f'({self.retry_max} s)')


def parse_device(text) -> Optional[Union[int, str]]:
    """Read the device setting: None (default device), an index (int >= 0) or a name substring."""
    text = str(text).strip()
    if not text:
        return None
    if text.lstrip('-').isdigit():
        index = int(text)
        if index < 0:
            raise CaptureSettingError(f'device index must be >= 0, got {index}')
        return index
    return text


def parse_latency(text) -> Union[str, float]:
    """Read the suggested latency setting: ``'high'``, ``'low'`` or a positive number of seconds."""
    text = str(text).strip().lower()
    if text in ('high', 'low'):
        return text
    try:
        value = float(text)
    except ValueError:
        raise CaptureSettingError(f'latency must be "high", "low" or seconds, got {text!r}') from None
    if not (math.isfinite(value) and value > 0):
        raise CaptureSettingError(f'latency must be a positive number of seconds, got {text!r}')
    return value


@dataclass(frozen=True)
class CaptureFormat:
    """
    The stream to open and how its channels become the array's microphones.

    Attributes
    ----------
    sample_rate : float
        Hz.
    packet_samples : int
        Samples per packet.
    channels : int
        Channels opened on the device.
    names : tuple of str
        Microphone names in array-file order.
    channel_index : ndarray (n_mics,) int
        Device channel of each microphone, in ``names`` order.
    device_timeout_s : float
        Time without blocks after which the device counts as lost, s.

    """

    sample_rate: float
    packet_samples: int
    channels: int
    names: Tuple[str, ...]
    channel_index: np.ndarray
    device_timeout_s: float

    @property
    def packet_duration_s(self) -> float:
        """Duration of one packet, s."""
        return self.packet_samples / self.sample_rate


def capture_format(settings: CaptureSettings, config) -> CaptureFormat:
    """Complete ``settings`` from the array file ``config`` (an `ArrayConfig`); refuse too few channels."""
    sample_rate = float(settings.sample_rate or config.sample_rate)
    packet_samples = int(settings.packet_samples or config.packet_samples)
    channels = int(settings.channels or config.n_channels)
    if channels < config.n_channels:
        raise CaptureSettingError(f'channels={channels} is less than the array file needs '
                                  f'(highest microphone channel + 1 = {config.n_channels})')
    timeout = settings.device_timeout or max(MIN_DEVICE_TIMEOUT_S,
                                             DEVICE_TIMEOUT_PACKETS * packet_samples / sample_rate)
    return CaptureFormat(sample_rate, packet_samples, channels, tuple(config.names),
                         np.array([m.channel for m in config.microphones]), timeout)
