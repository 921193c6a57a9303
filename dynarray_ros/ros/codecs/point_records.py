# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Typed per-point fields of a sensor_msgs/PointCloud2: the layout the point-table codecs share.

A table cloud is one row (``height`` 1) of points whose fields are scalars (``count`` 1) of the
PointField types in ``FIELD_TYPES``. :func:`records_cloud` builds one from a numpy structured array (its
field names, types and order become the PointFields, packed little-endian without padding);
:func:`cloud_records` reads named fields back as a structured array, checking each field's presence,
type and extent, and the data length. The message codecs (``evidence_grid``, ``source_table``,
``microphone_table``) say which fields their message has.
"""

from typing import Sequence, Tuple

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from dynarray_ros.ros.codecs.stamps import ConversionError, header

#: PointField datatype -> (numpy type code, bytes)
FIELD_TYPES = {PointField.INT8: ('i1', 1), PointField.UINT8: ('u1', 1), PointField.INT16: ('i2', 2),
               PointField.UINT16: ('u2', 2), PointField.INT32: ('i4', 4), PointField.UINT32: ('u4', 4),
               PointField.FLOAT32: ('f4', 4), PointField.FLOAT64: ('f8', 8)}
_DATATYPE_OF = {np.dtype(code).newbyteorder('<'): t for t, (code, _) in FIELD_TYPES.items()}
# numpy structured dtypes hold their itemsize in a C int
MAX_POINT_STEP = 2**31 - 1


def records_cloud(records: np.ndarray, frame_id: str, stamp) -> PointCloud2:
    """
    Build a one-row PointCloud2 of ``records`` (numpy structured array (n,) of `FIELD_TYPES` scalars).

    ``is_dense`` is True when every floating-point value is finite.
    """
    rec = np.ascontiguousarray(records)
    dtype = rec.dtype.newbyteorder('<')
    packed = np.dtype([(n, dtype.fields[n][0]) for n in dtype.names])
    out = np.empty(len(rec), dtype=packed)
    for n in dtype.names:
        out[n] = rec[n]
    fields, dense = [], True
    for n in packed.names:
        ftype, offset = packed.fields[n]
        datatype = _DATATYPE_OF.get(ftype)
        if datatype is None:
            raise ConversionError(f'field {n!r}: type {ftype} has no PointField datatype')
        fields.append(PointField(name=n, offset=offset, datatype=datatype, count=1))
        if ftype.kind == 'f':
            dense = dense and bool(np.isfinite(out[n]).all())
    step = packed.itemsize
    msg = PointCloud2(header=header(stamp, frame_id), height=1, width=len(out), is_bigendian=False,
                      point_step=step, row_step=step * len(out), is_dense=dense)
    msg.fields = fields
    msg.data = out.tobytes()
    return msg


def cloud_records(msg: PointCloud2, spec: Sequence[Tuple[str, int]]) -> np.ndarray:
    """
    Read the fields ``spec`` (``(name, PointField datatype)`` each) of every point of ``msg``.

    Returns a structured array (n_points,) with those fields in native byte order. Raises
    :class:`ConversionError` when a field is missing, of another type, not inside ``point_step``, or the
    data is truncated.
    """
    by_name = {f.name: f for f in msg.fields}
    names, formats, offsets = [], [], []
    order = '>' if msg.is_bigendian else '<'
    for name, datatype in spec:
        f = by_name.get(name)
        if f is None:
            raise ConversionError(f'point cloud has no field {name!r} (fields: {sorted(by_name)})')
        code, size = FIELD_TYPES[datatype]
        if f.datatype != datatype or f.offset + size > msg.point_step:
            raise ConversionError(f'point cloud field {name!r} is not a {code} inside point_step')
        names.append(name)
        formats.append(order + code)
        offsets.append(f.offset)
    count = int(msg.width) * int(msg.height)
    if msg.point_step > MAX_POINT_STEP:
        raise ConversionError(f'point cloud point_step {msg.point_step} bytes is implausibly large '
                              f'(limit {MAX_POINT_STEP})')
    if msg.point_step <= 0 or len(msg.data) < count * msg.point_step:
        raise ConversionError(f'point cloud data truncated: {len(msg.data)} bytes for {count} points')
    dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': msg.point_step})
    rec = np.frombuffer(memoryview(msg.data).cast('B'), dtype=dtype, count=count)
    out = np.empty(count, dtype=[(n, np.dtype(fmt[1:])) for n, fmt in zip(names, formats)])
    for n in names:
        out[n] = rec[n]
    return out


#: the upper triangle of a (3, 3) position covariance (m^2) as FLOAT32 fields, row by row
COVARIANCE_FIELDS = (('cov_xx', PointField.FLOAT32), ('cov_xy', PointField.FLOAT32),
                     ('cov_xz', PointField.FLOAT32), ('cov_yy', PointField.FLOAT32),
                     ('cov_yz', PointField.FLOAT32), ('cov_zz', PointField.FLOAT32))
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def put_covariances(records: np.ndarray, covariances):
    """Write ``covariances`` (n, 3, 3) m^2 into the `COVARIANCE_FIELDS` of ``records`` (n,)."""
    cov = np.asarray(covariances, dtype=float).reshape(-1, 3, 3)
    for (name, _), (i, j) in zip(COVARIANCE_FIELDS, _UPPER):
        records[name] = cov[:, i, j]


def covariances_of(records: np.ndarray) -> np.ndarray:
    """Read the symmetric covariances (n, 3, 3) m^2 from the `COVARIANCE_FIELDS` of ``records`` (n,)."""
    out = np.empty((len(records), 3, 3))
    for (name, _), (i, j) in zip(COVARIANCE_FIELDS, _UPPER):
        out[:, i, j] = out[:, j, i] = records[name]
    return out
