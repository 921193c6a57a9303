# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""array_geometry: the reported ambiguities are exactly the motions that leave all TDOAs unchanged."""

import numpy as np
import pytest

from dynarray_ros.acoustics.array_geometry import analyze_geometry
from dynarray_ros.core.spatial_grid import GridSpec

GRID = GridSpec(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]), 0.1)
C = 343.0


def _tdoas(mics, source):
    d = np.linalg.norm(mics - source, axis=1)
    i, j = np.triu_indices(len(mics), 1)
    return (d[j] - d[i]) / C


def _rotation(axis, angle):
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_collinear_rotation_about_axis_is_invisible():
    rng = np.random.default_rng(1)
    direction = np.array([1.0, 2.0, 0.5])
    direction /= np.linalg.norm(direction)
    base = np.array([0.2, -0.4, 1.0])
    mics = base + np.outer([-0.6, -0.1, 0.3, 0.7], direction)
    rep = analyze_geometry(mics, grid=GRID)
    assert rep.rank == 1 and rep.collinear and not rep.coplanar
    assert abs(abs(rep.axis @ direction) - 1) < 1e-9
    assert 'collinear' in rep.resolvable and 'angle' in rep.resolvable
    src = np.array([1.5, 0.3, 2.0])
    moved = base + _rotation(rep.axis, rng.uniform(0.5, 2.5)) @ (src - base)
    assert np.linalg.norm(moved - src) > 0.3
    np.testing.assert_allclose(_tdoas(mics, moved), _tdoas(mics, src), atol=1e-12)


def test_coplanar_mirror_is_invisible_and_grid_share_reported():
    mics = np.array([[0.0, 0.15, 1.2], [0.0, -0.15, 1.2], [1.0, 0.5, 1.2], [-0.7, 1.1, 1.2]])
    rep = analyze_geometry(mics, ['rl', 'rr', 'wa', 'wb'], grid=GRID)
    assert rep.rank == 2 and rep.coplanar
    assert abs(abs(rep.normal[2]) - 1) < 1e-9
    src = np.array([1.0, -1.0, 0.4])
    mirror = src.copy()
    mirror[2] = 2 * 1.2 - src[2]
    np.testing.assert_allclose(_tdoas(mics, mirror), _tdoas(mics, src), atol=1e-12)
    # z in [0, 3] about the plane z = 1.2: cells with z in [0, 2.4] have a mirror inside (80 %)
    assert rep.mirror_in_grid_fraction == pytest.approx(0.8, abs=0.03)
    assert 'mirror' in rep.summary()
    # the same plane below a grid that lies entirely above it: no ambiguity inside the grid
    high = GridSpec(np.array([-1.0, -1.0, 1.5]), np.array([1.0, 1.0, 2.5]), 0.1)
    rep2 = analyze_geometry(mics, grid=high)
    assert rep2.mirror_in_grid_fraction == 0.0
    assert not any('mirror' in w for w in rep2.warnings)


def test_three_d_set_resolves_the_mirror():
    mics = np.array([[0.0, 0.15, 1.2], [0.0, -0.15, 1.2], [1.0, 0.5, 0.3], [-0.7, 1.1, 2.0]])
    rep = analyze_geometry(mics, grid=GRID)
    assert rep.rank == 3 and rep.full_3d and not rep.warnings
    src = np.array([2.0, 2.0, 2.0])
    n = np.cross(mics[1] - mics[0], mics[2] - mics[0])
    n /= np.linalg.norm(n)
    mirror = src - 2 * ((src - mics[0]) @ n) * n
    # the fourth microphone sees the mirror image several samples (at 11025 Hz) off
    assert np.max(np.abs(_tdoas(mics, mirror) - _tdoas(mics, src))) > 4 / 11025


def test_coincident_microphones_are_degenerate_pairs_and_do_not_count_for_rank():
    mics = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0002], [1.0, 0.0, 1.0]])
    rep = analyze_geometry(mics, ['a', 'b', 'c'], grid=GRID)
    assert [(a, b) for a, b, _ in rep.degenerate_pairs] == [('a', 'b')]
    # a and b are one place: two distinct positions, a line
    assert rep.rank == 1 and 'two distinct' in rep.resolvable
    assert any('same place' in w for w in rep.warnings)
    all_one = analyze_geometry(np.zeros((3, 3)))
    assert all_one.rank == 0 and 'nothing is resolvable' in all_one.resolvable
    assert len(all_one.degenerate_pairs) == 3


def test_outside_grid_and_tolerance():
    mics = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.005], [4.0, 0.0, 3.5]])
    rep = analyze_geometry(mics, ['a', 'b', 'c', 'far'], grid=GRID)
    assert rep.outside_grid == ['far'] and rep.rank == 3
    flat = analyze_geometry(mics[:3].tolist() + [[1.0, 1.0, 0.995]], tolerance=0.01)
    assert flat.rank == 2 and flat.thickness < 0.01
    strict = analyze_geometry(mics[:3].tolist() + [[1.0, 1.0, 0.995]], tolerance=0.001)
    assert strict.rank == 3


def test_bad_positions_raise():
    with pytest.raises(ValueError, match='shape'):
        analyze_geometry(np.zeros((3, 2)))
    with pytest.raises(ValueError, match='finite'):
        analyze_geometry([[0, 0, np.nan], [1, 0, 0]])
