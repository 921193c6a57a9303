# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The table codecs: ``source_table``, ``microphone_table``, ``source_pose`` and the shared point records."""

from dataclasses import replace
import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from sensor_msgs.msg import PointField  # noqa: E402

from dynarray_ros.acoustics.source_extraction import SourceCluster  # noqa: E402
from dynarray_ros.ros.codecs.microphone_table import (  # noqa: E402
    microphone_table, MICROPHONE_TABLE_FIELDS, microphone_table_rows, MicrophoneRow)
from dynarray_ros.ros.codecs.point_records import cloud_records, records_cloud  # noqa: E402
from dynarray_ros.ros.codecs.source_table import (  # noqa: E402
    source_table, SOURCE_TABLE_FIELDS, source_table_rows)
from dynarray_ros.ros.codecs.sources import (  # noqa: E402
    ORIENTATION_VARIANCE, source_pose, source_pose_to_position)
from dynarray_ros.ros.codecs.stamps import ConversionError, time_to_ns  # noqa: E402

COV = np.array([[4e-3, 1e-3, -5e-4], [1e-3, 2e-3, 2e-4], [-5e-4, 2e-4, 1e-3]])


def _cluster(pos, lc, n, spread=COV, margin=0.5, score=2.0, level=0.01):
    return SourceCluster(np.array(pos, dtype=float), lc, n, 0.9, np.arange(n), spread=spread,
                         posterior_mean=np.array(pos, dtype=float), margin=margin, score=score, level=level)


def test_source_table_round_trip_with_the_documented_fields():
    clusters = [_cluster([1.0, -2.0, 0.5], 120.5, 14),
                _cluster([0.25, 0.75, 1.5], 80.0, 3, COV * 2, math.nan, math.nan, math.nan)]
    msg = source_table(clusters, [7, 2], 'map', 3.5)
    assert [(f.name, f.datatype, f.count) for f in msg.fields] == [(n, t, 1) for n, t in SOURCE_TABLE_FIELDS]
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'id', 'log_likelihood', 'margin', 'score',
                                            'level_db', 'n_cells', 'cov_xx', 'cov_xy', 'cov_xz', 'cov_yy',
                                            'cov_yz', 'cov_zz']
    types = {f.name: f.datatype for f in msg.fields}
    assert types['id'] == types['n_cells'] == PointField.UINT32
    assert types['margin'] == types['score'] == types['level_db'] == PointField.FLOAT32
    assert msg.header.frame_id == 'map' and time_to_ns(msg.header.stamp) == 3_500_000_000
    assert (msg.width, msg.height, msg.point_step) == (2, 1, 60) and not msg.is_dense  # NaN margin
    rows = source_table_rows(msg)
    assert [(r.id, r.n_cells) for r in rows] == [(7, 14), (2, 3)]
    np.testing.assert_allclose(rows[0].position, [1.0, -2.0, 0.5])
    assert rows[0].log_likelihood == pytest.approx(120.5) and rows[0].margin == pytest.approx(0.5)
    assert rows[0].score == pytest.approx(2.0) and rows[0].relative_margin == pytest.approx(0.25)
    assert math.isnan(rows[1].margin) and math.isnan(rows[1].score) and math.isnan(rows[1].relative_margin)
    assert rows[0].level_db == pytest.approx(-20.0) and math.isnan(rows[1].level_db)   # 0.01: -20 dB
    silent = source_table_rows(source_table([_cluster([0, 0, 1], 5.0, 1, level=0.0)], [1], 'map', 0))[0]
    assert math.isnan(silent.level_db)               # no cross-power at the point: no level in dB
    zero = source_table_rows(source_table([_cluster([0, 0, 1], 5.0, 1, score=0.0)], [1], 'map', 0))[0]
    assert math.isnan(zero.relative_margin)          # no energy at the point: nothing vouches for it
    np.testing.assert_allclose(rows[0].covariance, COV, rtol=1e-6)
    np.testing.assert_allclose(rows[1].covariance, 2 * COV, rtol=1e-6)
    assert source_table_rows(source_table([], [], 'map', 0)) == []
    no_cov = replace(clusters[0], spread=None)
    assert np.isnan(source_table_rows(source_table([no_cov], [1], 'map', 0))[0].covariance).all()
    with pytest.raises(ValueError):
        source_table(clusters, [1], 'map', 0)


def test_microphone_table_round_trip_with_the_documented_fields():
    rows = [MicrophoneRow(2, np.array([1.5, 0.5, 0.8]), COV, 0.0),
            MicrophoneRow(5, np.array([-1.0, 2.0, 0.4]), COV / 4, 0.4)]
    msg = microphone_table(rows, 'odom', 12.25)
    assert [(f.name, f.datatype) for f in msg.fields] == list(MICROPHONE_TABLE_FIELDS)
    assert {f.name: f.datatype for f in msg.fields}['channel'] == PointField.INT32
    assert [f.name for f in msg.fields][-1] == 'age' and msg.is_dense
    back = microphone_table_rows(msg)
    assert [(r.channel, r.age) for r in back] == [(2, 0.0), (5, pytest.approx(0.4))]
    np.testing.assert_allclose(back[1].position, [-1.0, 2.0, 0.4])
    np.testing.assert_allclose(back[1].covariance, COV / 4, rtol=1e-6)
    assert all(r.finite for r in back)
    bad = microphone_table([replace(rows[0], position=np.array([np.nan, 0, 0]))], 'odom', 1.0)
    assert not microphone_table_rows(bad)[0].finite       # read, for the node to refuse with a warning
    assert microphone_table_rows(microphone_table([], 'odom', 1.0)) == []


def test_tables_of_other_fields_are_refused():
    msg = source_table([_cluster([0, 0, 1], 5.0, 1)], [1], 'map', 0)
    with pytest.raises(ConversionError, match='no field'):
        microphone_table_rows(msg)
    fields = list(msg.fields)
    fields[3] = PointField(name='id', offset=12, datatype=PointField.FLOAT32, count=1)
    msg.fields = fields
    with pytest.raises(ConversionError, match="'id'"):
        source_table_rows(msg)
    # a table without the score or level_db field (as published before they were added) is refused, naming
    # the field
    for name in ('score', 'level_db'):
        old = [(n, t) for n, t in SOURCE_TABLE_FIELDS if n != name]
        rec = np.zeros(1, dtype=[(n, '<u4' if t == PointField.UINT32 else '<f4') for n, t in old])
        with pytest.raises(ConversionError, match=f"no field '{name}'"):
            source_table_rows(records_cloud(rec, 'map', 0))
    msg = microphone_table([MicrophoneRow(1, np.zeros(3), COV, 0.0)], 'odom', 0)
    msg.data = bytes(msg.data)[:-1]
    with pytest.raises(ConversionError, match='truncated'):
        microphone_table_rows(msg)


def test_point_records_round_trip_every_type_and_byte_order():
    rec = np.zeros(3, dtype=[('a', '<f8'), ('b', '>i2'), ('c', '<u1'), ('d', '<f4')])
    rec['a'], rec['b'], rec['c'], rec['d'] = [1.5, -2.0, 1e300], [-3, 4, 5], [0, 255, 7], [0.5, 1.0, np.inf]
    msg = records_cloud(rec, 'f', 0)
    assert [f.offset for f in msg.fields] == [0, 8, 10, 11] and msg.point_step == 15 and not msg.is_dense
    back = cloud_records(msg, [('d', PointField.FLOAT32), ('b', PointField.INT16), ('a', PointField.FLOAT64)])
    assert back['b'].tolist() == [-3, 4, 5] and back['a'].tolist() == [1.5, -2.0, 1e300]
    with pytest.raises(ConversionError):
        records_cloud(np.zeros(1, dtype=[('s', 'U3')]), 'f', 0)


def test_source_pose_carries_the_position_covariance_and_an_unknown_orientation():
    msg = source_pose([1.0, 2.0, 0.5], COV, 'map', 4.0)
    assert msg.header.frame_id == 'map'
    full = np.array(msg.pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(full[:3, :3], COV)
    np.testing.assert_allclose(full[3:, 3:], np.eye(3) * ORIENTATION_VARIANCE)
    assert not full[:3, 3:].any() and not full[3:, :3].any()
    o = msg.pose.pose.orientation
    assert (o.x, o.y, o.z, o.w) == (0.0, 0.0, 0.0, 1.0)
    stamp, pos, cov = source_pose_to_position(msg)
    assert stamp == 4_000_000_000 and pos.tolist() == [1.0, 2.0, 0.5]
    np.testing.assert_allclose(cov, COV)
    msg.pose.covariance[0] = math.nan
    with pytest.raises(ConversionError, match='covariance'):
        source_pose_to_position(msg)
