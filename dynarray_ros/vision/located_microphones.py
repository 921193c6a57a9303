# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The wireless microphones a tracker holds at an image's stamp: what the ``microphone_table`` lists.

Per track, at stamp ``t`` (s): its position (3,) m, its full covariance (3, 3) m^2 predicted to ``t`` (the
track's covariance plus the process noise since its last sighting: `MicrophoneTracker.known`), and its
age ``t - last_seen`` s. Tracks older than the tracker's timeout are expired first (the tracker reports
them as lost events).
"""

from dataclasses import dataclass
from typing import List

import numpy as np


@dataclass(frozen=True)
class LocatedMicrophone:
    """One microphone of the table: ``name``, ``channel``, ``position`` (3,) m, ``covariance``, ``age`` s."""

    name: str
    channel: int
    position: np.ndarray
    covariance: np.ndarray
    age: float


def located_microphones(tracker, stamp: float) -> List[LocatedMicrophone]:
    """Return the microphones ``tracker`` (`vision.mic_tracking.MicrophoneTracker`) holds at ``stamp``."""
    known = tracker.known(float(stamp))
    out = []
    for name in sorted(known):
        m = known[name]
        age = max(float(stamp) - tracker.tracks[name].last_seen, 0.0)
        out.append(LocatedMicrophone(name, m.channel, m.position, m.covariance, age))
    return out
