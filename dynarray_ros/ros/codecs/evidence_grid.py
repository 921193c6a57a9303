# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``evidence_grid`` cloud (sensor_msgs/PointCloud2, FLOAT32 x, y, z, intensity): build and read."""

from typing import Sequence

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from dynarray_ros.acoustics.evidence_grid import logit, sigmoid
from dynarray_ros.ros.codecs.point_records import cloud_records, records_cloud
from dynarray_ros.ros.codecs.stamps import ConversionError

#: the cloud's fields, in order
EVIDENCE_FIELDS = ('x', 'y', 'z', 'intensity')


def evidence_cloud(points, intensity, frame_id: str, stamp) -> PointCloud2:
    """
    Build the ``evidence_grid`` topic: one point per cell, FLOAT32 fields x, y, z (m) and intensity.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Cell centres, m, in ``frame_id``.
    intensity : array_like, shape (n,)
        Per cell value (the probability) that rviz colours by.
    frame_id : str
        World frame.
    stamp : Time, int ns or float s
        Time of the last evidence update.

    """
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    val = np.asarray(intensity, dtype=np.float32).reshape(-1)
    if len(val) != len(pts):
        raise ConversionError(f'{len(pts)} points but {len(val)} intensities')
    rec = np.empty(len(pts), dtype=[(n, '<f4') for n in EVIDENCE_FIELDS])
    rec['x'], rec['y'], rec['z'] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec['intensity'] = val
    return records_cloud(rec, frame_id, stamp)


def cloud_fields(msg: PointCloud2, names: Sequence[str]) -> np.ndarray:
    """
    Read FLOAT32 fields ``names`` of a one-row (or unordered) PointCloud2 as an (n_points, len(names)) array.

    Raises :class:`ConversionError` when a field is missing, not FLOAT32, or the data is truncated
    (``point_records.cloud_records``).
    """
    rec = cloud_records(msg, [(n, PointField.FLOAT32) for n in names])
    if not len(rec):
        return np.zeros((0, len(names)))
    return np.stack([rec[n].astype(np.float64) for n in names], axis=1)


#: what ``evidence_grid`` may carry in its intensity field
INTENSITY_MODES = ('probability', 'log_odds', 'relative')


def evidence_points(log_odds, grid, threshold: float, mode: str):
    """
    Return the cells ``evidence_grid`` shows and their intensities: ``(centres (n, 3) m, values (n,))``.

    Cells with a probability above ``threshold`` are kept; ``mode`` (`INTENSITY_MODES`) is what the
    intensity carries: the probability, the raw log-odds (which keep their contrast where probabilities
    saturate at 1), or the log-odds over the grid maximum clipped to [0, 1]. ``log_odds`` is (n_cells,)
    over ``grid`` (a ``core.spatial_grid.GridSpec``); only the kept cells' centres are computed.
    """
    limit = logit(threshold) if 0.0 < threshold < 1.0 else (-np.inf if threshold <= 0.0 else np.inf)
    keep = log_odds > limit
    if mode == 'log_odds':
        value = log_odds[keep]
    elif mode == 'relative':
        peak = float(log_odds.max())
        value = np.clip(log_odds[keep] / peak, 0.0, 1.0) if peak > 0 else np.zeros(int(keep.sum()))
    else:
        value = sigmoid(log_odds[keep])
    ix, iy, iz = np.unravel_index(np.flatnonzero(keep), grid.shape)
    centres = np.stack([grid.axis_centers(0)[ix], grid.axis_centers(1)[iy], grid.axis_centers(2)[iz]], axis=1)
    return centres, value
