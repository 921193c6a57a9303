# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Per-channel input levels of a short recording: RMS and peak in dBFS, clipped samples, dead or clipped flags.

Used at bring-up to check that every microphone of the array file reaches its channel at a sane level.
Samples are float32 in [-1, 1] (full scale = 1, as sounddevice delivers them).
"""

from dataclasses import dataclass
from typing import List, Sequence, Tuple

import numpy as np

from dynarray_ros.core.text_table import text_table

# dBFS reported for an all-zero channel instead of -inf
FLOOR_DBFS = -200.0
# |sample| at or above this counts as clipped: the largest 16-bit code (32767/32768), so a converter of
# any depth at full scale is caught
CLIP_LEVEL = 1.0 - 2.0 ** -15
# a channel whose peak-to-peak span is below this is constant (silent or stuck): 16-bit LSB / 2
DEAD_SPAN = 2.0 ** -16
# more clipped samples than this fraction of the recording flags the channel clipped (a single over is
# tolerated: it is a transient, not a gain set too high)
CLIP_FRACTION = 1e-4
# the columns of format_levels
LEVEL_COLUMNS = (('name', 16, '<'), ('channel', 7, '>'), ('rms dBFS', 9, '>'), ('peak dBFS', 9, '>'),
                 ('clipped', 8, '>'), ('flag', 7, '<'))


@dataclass(frozen=True)
class ChannelLevel:
    """The level of one microphone's channel; dB values are dBFS (full scale = amplitude 1)."""

    name: str
    channel: int
    rms_dbfs: float
    peak_dbfs: float
    clipped_samples: int
    dead: bool
    clipped: bool

    @property
    def flag(self) -> str:
        """Return ``'DEAD'``, ``'CLIPPED'`` or ``'ok'``."""
        return 'DEAD' if self.dead else 'CLIPPED' if self.clipped else 'ok'


def to_dbfs(amplitude: float) -> float:
    """Return ``20 log10(amplitude)``, or :data:`FLOOR_DBFS` for zero."""
    return 20.0 * np.log10(amplitude) if amplitude > 0 else FLOOR_DBFS


def channel_levels(frames: np.ndarray, microphones: Sequence[Tuple[str, int]]) -> List[ChannelLevel]:
    """
    Measure each microphone's channel of a recording.

    Parameters
    ----------
    frames : ndarray, shape (n_samples, n_channels)
        The recording, device channel order, full scale 1.
    microphones : sequence of (name, channel)
        The channels to measure, in the order returned.

    """
    frames = np.asarray(frames, dtype=np.float64)
    levels = []
    for name, channel in microphones:
        x = frames[:, channel]
        clipped = int(np.count_nonzero(np.abs(x) >= CLIP_LEVEL))
        dead = x.size == 0 or float(np.ptp(x)) < DEAD_SPAN
        levels.append(ChannelLevel(
            name=name, channel=int(channel),
            rms_dbfs=to_dbfs(float(np.sqrt(np.mean(x ** 2)))) if x.size else FLOOR_DBFS,
            peak_dbfs=to_dbfs(float(np.max(np.abs(x)))) if x.size else FLOOR_DBFS,
            clipped_samples=clipped, dead=dead,
            clipped=clipped > CLIP_FRACTION * max(x.size, 1)))
    return levels


def format_levels(levels: Sequence[ChannelLevel]) -> str:
    """Return the levels as a text table, one line per microphone."""
    return text_table(LEVEL_COLUMNS, [(lv.name, str(lv.channel), f'{lv.rms_dbfs:.1f}', f'{lv.peak_dbfs:.1f}',
                                       str(lv.clipped_samples), lv.flag) for lv in levels])
