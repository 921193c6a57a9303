# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Tests of rigid transforms, quaternions, pose interpolation and the speed of sound."""

import math

import numpy as np
import pytest

from dynarray_ros.core.geometry import (matrix_to_quaternion, PoseBuffer, quaternion_to_matrix, slerp,
                                        speed_of_sound, Transform)


def _axis_angle_quaternion(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[axis * math.sin(angle / 2), math.cos(angle / 2)]


def test_quaternion_matrix_known_rotation():
    # 90 deg about z maps x to y
    R = quaternion_to_matrix(_axis_angle_quaternion([0, 0, 1], math.pi / 2))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [-1, 0, 0], atol=1e-12)


def test_quaternion_round_trip_random():
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = quaternion_to_matrix(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        q2 = matrix_to_quaternion(R)
        assert q2[3] >= 0
        # q and -q are the same rotation
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-9


def test_quaternion_rejects_bad_input():
    with pytest.raises(ValueError, match='not finite'):
        quaternion_to_matrix([0, 0, np.nan, 1])
    with pytest.raises(ValueError, match='unit quaternion'):
        quaternion_to_matrix([0, 0, 0, 2])
    # slightly off unit is renormalised
    R = quaternion_to_matrix([0, 0, 0, 1.001])
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match='proper rotation'):
        matrix_to_quaternion(np.diag([1.0, 1.0, -1.0]))


def test_transform_from_pose_keeps_its_quaternion_and_checks_its_input():
    rng = np.random.default_rng(3)
    for _ in range(100):
        q = rng.normal(size=4)
        q *= 1.004 / np.linalg.norm(q)          # nearly unit, either sign of w
        T = Transform.from_pose(rng.normal(size=3), q)
        np.testing.assert_allclose(T.rotation @ T.rotation.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(T.rotation) > 0
        q_matrix = matrix_to_quaternion(T.rotation)
        np.testing.assert_allclose(T.quaternion, q_matrix, atol=1e-12)   # the same as the matrix's
        assert T.quaternion[3] >= 0 and not T.quaternion.flags.writeable
        plain = Transform(T.rotation, T.translation)                      # made from a matrix
        np.testing.assert_allclose(plain.quaternion, q_matrix, atol=0)
    with pytest.raises(ValueError, match='not finite'):
        Transform.from_pose([0.0, np.inf, 0.0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match='shape'):
        Transform.from_pose([0.0, 0.0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match='unit quaternion'):
        Transform.from_pose([0.0, 0.0, 0.0], [0, 0, 0.5, 0.5])
    with pytest.raises(ValueError, match='not finite'):
        Transform.from_pose([0.0, 0.0, 0.0], [0, 0, np.inf, 1])


def test_transform_compose_inverse_apply():
    rng = np.random.default_rng(2)
    qa = rng.normal(size=4)
    qb = rng.normal(size=4)
    T_ab = Transform.from_pose([1.0, -2.0, 0.5], qa / np.linalg.norm(qa))
    T_bc = Transform.from_pose([0.3, 0.1, -1.0], qb / np.linalg.norm(qb))
    p_c = rng.normal(size=(5, 3))
    T_ac = T_ab.compose(T_bc)
    np.testing.assert_allclose(T_ac.apply(p_c), T_ab.apply(T_bc.apply(p_c)), atol=1e-12)
    np.testing.assert_allclose(T_ac.inverse().apply(T_ac.apply(p_c)), p_c, atol=1e-12)
    np.testing.assert_allclose(T_ab.compose(T_ab.inverse()).as_matrix(), np.eye(4), atol=1e-12)
    # single point keeps its shape
    assert T_ab.apply([0.0, 0.0, 0.0]).shape == (3,)
    np.testing.assert_allclose(T_ab.apply([0.0, 0.0, 0.0]), [1.0, -2.0, 0.5])


def test_slerp_halfway_is_half_angle():
    q0 = _axis_angle_quaternion([0, 0, 1], 0.0)
    q1 = _axis_angle_quaternion([0, 0, 1], 1.2)
    np.testing.assert_allclose(slerp(q0, q1, 0.25), _axis_angle_quaternion([0, 0, 1], 0.3), atol=1e-12)
    # short way round: -q1 is the same rotation
    np.testing.assert_allclose(slerp(q0, -q1, 0.5), _axis_angle_quaternion([0, 0, 1], 0.6), atol=1e-12)


def test_pose_buffer_interpolates_lerp_and_slerp():
    buf = PoseBuffer(tolerance_s=0.05)
    buf.add_pose(10.0, [0.0, 0.0, 0.0], _axis_angle_quaternion([0, 0, 1], 0.0))
    buf.add(11.0, Transform.from_pose([2.0, 0.0, 0.0], _axis_angle_quaternion([0, 0, 1], 1.0)))
    T = buf.at(10.25)
    np.testing.assert_allclose(T.translation, [0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T.quaternion, _axis_angle_quaternion([0, 0, 1], 0.25), atol=1e-12)
    # held within tolerance at the ends, None beyond
    np.testing.assert_allclose(buf.at(11.04).translation, [2.0, 0.0, 0.0])
    assert buf.at(11.06) is None
    assert buf.at(9.9) is None
    assert buf.at(float('nan')) is None
    assert PoseBuffer().at(0.0) is None


def test_pose_buffer_out_of_order_and_bounded():
    buf = PoseBuffer(max_poses=3, max_span_s=100.0)
    for t in [3.0, 1.0, 2.0, 4.0]:
        buf.add_pose(t, [t, 0.0, 0.0], [0, 0, 0, 1])
    assert len(buf) == 3
    assert buf.span == (2.0, 4.0)
    np.testing.assert_allclose(buf.at(2.5).translation, [2.5, 0, 0])
    span_buf = PoseBuffer(max_span_s=1.0)
    for t in np.arange(0.0, 5.01, 0.5):
        span_buf.add_pose(t, [0, 0, 0], [0, 0, 0, 1])
    assert span_buf.span == (4.0, 5.0)


def test_pose_buffer_rejects_bad_poses():
    buf = PoseBuffer()
    with pytest.raises(ValueError):
        buf.add_pose(0.0, [0, 0, np.nan], [0, 0, 0, 1])
    with pytest.raises(ValueError):
        buf.add_pose(0.0, [0, 0, 0], [0, 0, 0, 0.5])
    with pytest.raises(ValueError):
        buf.add_pose(float('inf'), [0, 0, 0], [0, 0, 0, 1])
    assert len(buf) == 0


def test_speed_of_sound():
    assert speed_of_sound() == 343.0
    assert speed_of_sound(0.0) == pytest.approx(331.3)
    assert speed_of_sound(20.0) == pytest.approx(343.2, abs=0.1)
    with pytest.raises(ValueError):
        speed_of_sound(-300.0)


def _still(buf, stamps):
    return [buf.add_pose(t, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]) for t in stamps]


def test_pose_buffer_refuses_a_far_future_pose_and_keeps_taking_good_ones():
    buf = PoseBuffer(max_span_s=30.0, max_time_jump_s=5.0, time_confirm=3)
    _still(buf, np.arange(0.0, 10.0, 0.05))
    assert _still(buf, [1e6]) == ['time_jump'] and 'ahead' in buf.last_rejection
    assert set(_still(buf, np.arange(10.0, 12.0, 0.05))) == {'ok'}
    assert buf.span[0] == 0.0 and buf.at(11.0) is not None and buf.n_time_jumps == 1
    assert _still(buf, [-100.0]) == ['time_jump']           # older than the span kept: refused too
    assert buf.n_reanchors == 0 and buf.at(5.0) is not None


def test_pose_buffer_re_anchors_on_a_timeline_behind_and_continues_one_ahead_without_interpolating():
    buf = PoseBuffer(max_span_s=30.0, max_time_jump_s=5.0, time_confirm=3)
    _still(buf, np.arange(100.0, 110.0, 0.05))
    assert _still(buf, [1.0, 1.05, 1.1, 1.15]) == ['time_jump', 'time_jump', 'reanchored', 'ok']
    assert buf.span == (1.0, 1.15) and buf.n_reanchors == 1            # the old timeline is gone
    # ahead by 20 s (a restarted simulator with a later clock): the old poses stay, no lerp across
    buf.add_pose(1.2, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    assert buf.add_pose(21.2, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]) == 'time_jump'
    buf.add_pose(21.25, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    assert buf.add_pose(21.3, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]) == 'reanchored'
    assert buf.span == (1.0, 21.3) and buf.at(11.0) is None and buf.at(21.27) is not None
