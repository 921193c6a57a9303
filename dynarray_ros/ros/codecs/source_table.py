# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``source_table`` cloud (sensor_msgs/PointCloud2): one point per extracted source, built and read.

Fields (FLOAT32 unless said), in this order: ``x, y, z`` (m, world frame), ``id`` (UINT32: the source's
persistent id, ``acoustics.source_identity``), ``log_likelihood`` (the cluster's ``L_c``), ``margin``
(the refinement's log-likelihood ratio over the best rival point, NaN without refinement), ``score`` (the
refinement's direct + floor-image energy at the point, NaN without refinement), ``level_db`` (the source's
level, dB re full scale at 1 m, ``acoustics.source_level``: NaN without refinement), ``n_cells`` (UINT32:
cells in the cluster), ``cov_xx, cov_xy, cov_xz, cov_yy, cov_yz, cov_zz`` (the position covariance, m^2,
``SourceCluster.covariance``). Points are in rank order, best first; header stamp = the audio packet's
stamp, frame = the world frame.

``margin / score`` (``SourceRow.relative_margin``, ``source_extraction.relative_margin``) tells a doubtful
estimate.
"""

from dataclasses import dataclass
import math
from typing import List, Sequence

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from dynarray_ros.acoustics.source_extraction import relative_margin
from dynarray_ros.acoustics.source_level import level_db
from dynarray_ros.ros.codecs.point_records import (cloud_records, COVARIANCE_FIELDS, covariances_of,
                                                   put_covariances, records_cloud)

#: the cloud's fields and their PointField types, in order
SOURCE_TABLE_FIELDS = (('x', PointField.FLOAT32), ('y', PointField.FLOAT32), ('z', PointField.FLOAT32),
                       ('id', PointField.UINT32), ('log_likelihood', PointField.FLOAT32),
                       ('margin', PointField.FLOAT32), ('score', PointField.FLOAT32),
                       ('level_db', PointField.FLOAT32), ('n_cells', PointField.UINT32)) + COVARIANCE_FIELDS
_DTYPE = np.dtype([(n, '<u4' if t == PointField.UINT32 else '<f4') for n, t in SOURCE_TABLE_FIELDS])


@dataclass(frozen=True)
class SourceRow:
    """
    One decoded source (the fields of the module docstring).

    ``position`` (3,) m, ``level_db`` dB re full scale at 1 m, ``covariance`` (3, 3) m^2.
    """

    id: int
    position: np.ndarray
    log_likelihood: float
    margin: float
    score: float
    level_db: float
    n_cells: int
    covariance: np.ndarray

    @property
    def relative_margin(self) -> float:
        """``margin / score`` (``source_extraction.relative_margin``: NaN unless refined)."""
        return relative_margin(self.margin, self.score)


def source_table(clusters: Sequence, ids: Sequence[int], frame_id: str, stamp) -> PointCloud2:
    """
    Build ``source_table`` of ``clusters`` (``SourceCluster``-like, best first) with their ``ids``.

    A cluster without a covariance (``covariance`` None) gets NaN covariance fields.
    """
    if len(ids) != len(clusters):
        raise ValueError(f'{len(clusters)} clusters but {len(ids)} ids')
    rec = np.zeros(len(clusters), dtype=_DTYPE)
    covs = np.full((len(clusters), 3, 3), np.nan)
    for k, (c, i) in enumerate(zip(clusters, ids)):
        rec['x'][k], rec['y'][k], rec['z'][k] = (float(v) for v in c.centroid)
        rec['id'][k], rec['n_cells'][k] = int(i), int(c.n_cells)
        rec['log_likelihood'][k], rec['margin'][k] = float(c.log_likelihood), float(c.margin)
        rec['score'][k], rec['level_db'][k] = float(c.score), level_db(getattr(c, 'level', math.nan))
        if c.covariance is not None:
            covs[k] = c.covariance
    put_covariances(rec, covs)
    return records_cloud(rec, frame_id, stamp)


def source_table_rows(msg: PointCloud2) -> List[SourceRow]:
    """Read every point of a ``source_table`` (raises ``ConversionError`` for a cloud of other fields)."""
    rec = cloud_records(msg, SOURCE_TABLE_FIELDS)
    covs = covariances_of(rec)
    return [SourceRow(int(r['id']), np.array([r['x'], r['y'], r['z']], dtype=float),
                      float(r['log_likelihood']), float(r['margin']), float(r['score']), float(r['level_db']),
                      int(r['n_cells']), covs[k])
            for k, r in enumerate(rec)]
