# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What a fusion node does with each ``microphone_table``, and whether it still reads ``microphones`` markers.

A table lists every wireless microphone located at an image's stamp ``t``: channel (the array file's name
for it is looked up by channel), position, full covariance, age. Each row becomes a sighting stamped at
``t - age`` (the time it was last seen) with its covariance and that covariance's isotropic sigma; a row
with a non-finite value, a negative age or a covariance that is not positive semi-definite is refused
(a BAD entry: the store warns and counts it) and the other rows are used. The table is a snapshot: a
microphone of the previous table that is missing from it is marked lost at ``t``.

Once a table has arrived, the ``microphones`` markers no longer set positions (both come from the same
mic_localizer; the table carries the full covariance): each marker message received then is counted as
'microphones markers ignored'. Until then the markers are used, so graphs without a table still work.
"""

from typing import Callable, Iterable, Mapping, Optional, Set

import numpy as np

from dynarray_ros.acoustics.wireless_microphones import BAD, LOCATED, LOST
from dynarray_ros.core.microphone import isotropic_sigma

#: a covariance eigenvalue below minus this (m^2) is not rounding: the covariance is not PSD
PSD_TOLERANCE_M2 = 1e-9


def _usable(position, covariance, age) -> bool:
    """Tell whether a row's values are finite, its age >= 0 and its covariance symmetric PSD."""
    p, c = np.asarray(position, dtype=float), np.asarray(covariance, dtype=float)
    if not (np.isfinite(p).all() and np.isfinite(c).all() and np.isfinite(age) and age >= 0):
        return False
    return bool(np.allclose(c, c.T, atol=PSD_TOLERANCE_M2) and np.linalg.eigvalsh(c)[0] >= -PSD_TOLERANCE_M2)


class MicrophoneTableIntake:
    """
    Turns tables into wireless-store entries (module docstring).

    Parameters
    ----------
    sighting : callable(kind, text, channel, stamp, frame_id, *located)
        Where an entry goes (``acoustics.packet_fusion.PacketFusion.sighting``); ``located`` is
        ``(position, sigma, covariance)`` for LOCATED.
    count : callable(key)
        The node's diagnostics counter.
    names : mapping channel -> name, optional
        The array file's microphone names by channel. Each entry carries its row's name, so the store
        judges it by name: a robot channel is refused as a robot microphone, and channel 0 is a
        microphone like any other (not an unset marker's id 0).

    """

    def __init__(self, sighting: Callable, count: Callable[[str], None],
                 names: Optional[Mapping[int, str]] = None):
        self.sighting = sighting
        self.count = count
        self.names = dict(names or {})
        self.tables = 0
        self._channels: Set[int] = set()

    def take(self, stamp: float, frame_id: str, rows: Iterable):
        """
        Take one table at image ``stamp`` s in ``frame_id``.

        ``rows``: objects with ``channel`` (int), ``position`` (3,) m, ``covariance`` (3, 3) m^2, ``age`` s
        (e.g. ``ros.codecs.microphone_table.MicrophoneRow``).
        """
        self.tables += 1
        self.count('microphone tables')
        seen = set()
        for row in rows:
            channel, position, covariance, age = int(row.channel), row.position, row.covariance, row.age
            seen.add(channel)
            name = self.names.get(channel, '')
            if not _usable(position, covariance, age):
                self.sighting(BAD, name, channel, stamp, frame_id)
                continue
            cov = np.asarray(covariance, dtype=float)
            self.sighting(LOCATED, name, channel, float(stamp) - float(age), frame_id,
                          np.asarray(position, dtype=float), isotropic_sigma(cov), cov)
        for channel in sorted(self._channels - seen):
            self.sighting(LOST, self.names.get(channel, ''), channel, stamp, frame_id)
        self._channels = seen

    def markers_ignored(self) -> bool:
        """Tell whether ``microphones`` markers are to be ignored (a table arrived); counts each one."""
        if self.tables:
            self.count('microphones markers ignored')
            return True
        return False
