# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``evidence_grid`` cloud (sensor_msgs/PointCloud2, FLOAT32 x, y, z, intensity): build and read."""

from typing import Sequence

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from dynarray_ros.acoustics.evidence_grid import logit, sigmoid
from dynarray_ros.ros.codecs.stamps import ConversionError, header

_XYZI = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
         for i, n in enumerate(('x', 'y', 'z', 'intensity'))]
# numpy structured dtypes hold their itemsize in a C int
_MAX_POINT_STEP = 2**31 - 1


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
    rec = np.empty(len(pts), dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('intensity', '<f4')])
    rec['x'], rec['y'], rec['z'] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec['intensity'] = val
    msg = PointCloud2(header=header(stamp, frame_id), height=1, width=len(pts), is_bigendian=False,
                      point_step=16, row_step=16 * len(pts),
                      is_dense=bool(np.isfinite(pts).all() and np.isfinite(val).all()))
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in _XYZI]
    msg.data = rec.tobytes()
    return msg


def cloud_fields(msg: PointCloud2, names: Sequence[str]) -> np.ndarray:
    """
    Read FLOAT32 fields ``names`` of a one-row (or unordered) PointCloud2 as an (n_points, len(names)) array.

    Raises :class:`ConversionError` when a field is missing, not FLOAT32, or the data is truncated.
    """
    by_name = {f.name: f for f in msg.fields}
    offsets = []
    for n in names:
        f = by_name.get(n)
        if f is None:
            raise ConversionError(f'point cloud has no field {n!r} (fields: {sorted(by_name)})')
        if f.datatype != PointField.FLOAT32 or f.offset + 4 > msg.point_step:
            raise ConversionError(f'point cloud field {n!r} is not a FLOAT32 inside point_step')
        offsets.append(f.offset)
    count = int(msg.width) * int(msg.height)
    if msg.point_step > _MAX_POINT_STEP:
        raise ConversionError(f'point cloud point_step {msg.point_step} bytes is implausibly large '
                              f'(limit {_MAX_POINT_STEP})')
    if msg.point_step <= 0 or len(msg.data) < count * msg.point_step:
        raise ConversionError(f'point cloud data truncated: {len(msg.data)} bytes for {count} points')
    fmt = ('>' if msg.is_bigendian else '<') + 'f4'
    dtype = np.dtype({'names': list(names), 'formats': [fmt] * len(names), 'offsets': offsets,
                      'itemsize': msg.point_step})
    rec = np.frombuffer(memoryview(msg.data).cast('B'), dtype=dtype, count=count)
    if not count:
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
