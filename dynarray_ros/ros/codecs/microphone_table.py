# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``microphone_table`` cloud (sensor_msgs/PointCloud2): the located wireless microphones, built and read.

One point per microphone the tracker holds after an image, in the world frame, header stamp = the image's
stamp. Fields (FLOAT32 unless said), in this order: ``x, y, z`` (m), ``channel`` (INT32: the microphone's
channel in the array file, which names it: a reader takes the name from its own array file by channel),
``cov_xx, cov_xy, cov_xz, cov_yy, cov_yz, cov_zz`` (the track's full position covariance at the image
stamp, m^2, process noise since the last sighting included), ``age`` (s from the microphone's last
sighting to the image stamp; 0 for a microphone seen in this image). The table is a snapshot: a
microphone missing from it is no longer located.
"""

from dataclasses import dataclass
from typing import Iterable, List

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from dynarray_ros.ros.codecs.point_records import (cloud_records, COVARIANCE_FIELDS, covariances_of,
                                                   put_covariances, records_cloud)

#: the cloud's fields and their PointField types, in order
MICROPHONE_TABLE_FIELDS = ((('x', PointField.FLOAT32), ('y', PointField.FLOAT32), ('z', PointField.FLOAT32),
                            ('channel', PointField.INT32)) + COVARIANCE_FIELDS
                           + (('age', PointField.FLOAT32),))
_DTYPE = np.dtype([(n, '<i4' if t == PointField.INT32 else '<f4') for n, t in MICROPHONE_TABLE_FIELDS])


@dataclass(frozen=True)
class MicrophoneRow:
    """One located microphone: ``channel``, ``position`` (3,) m, ``covariance`` (3, 3) m^2, ``age`` s."""

    channel: int
    position: np.ndarray
    covariance: np.ndarray
    age: float

    @property
    def finite(self) -> bool:
        """Tell whether position, covariance and age are all finite."""
        return bool(np.isfinite(self.position).all() and np.isfinite(self.covariance).all()
                    and np.isfinite(self.age))


def microphone_table(rows: Iterable[MicrophoneRow], frame_id: str, stamp) -> PointCloud2:
    """Build ``microphone_table`` of ``rows`` in ``frame_id`` (world) at ``stamp`` (the image's)."""
    rows = list(rows)
    rec = np.zeros(len(rows), dtype=_DTYPE)
    for k, r in enumerate(rows):
        rec['x'][k], rec['y'][k], rec['z'][k] = (float(v) for v in r.position)
        rec['channel'][k], rec['age'][k] = int(r.channel), float(r.age)
    put_covariances(rec, [r.covariance for r in rows] if rows else np.zeros((0, 3, 3)))
    return records_cloud(rec, frame_id, stamp)


def microphone_table_rows(msg: PointCloud2) -> List[MicrophoneRow]:
    """Read every point of a ``microphone_table`` (raises ``ConversionError`` for a cloud of other fields)."""
    rec = cloud_records(msg, MICROPHONE_TABLE_FIELDS)
    covs = covariances_of(rec)
    return [MicrophoneRow(int(r['channel']), np.array([r['x'], r['y'], r['z']], dtype=float), covs[k],
                          float(r['age'])) for k, r in enumerate(rec)]
