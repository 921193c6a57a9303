# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Tests of the regular world-fixed cell grid."""

import numpy as np
import pytest

from dynarray_ros.core.spatial_grid import GridSpec


def test_shape_and_centers_c_order():
    g = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.1)
    assert g.shape == (60, 60, 30)
    assert g.n_cells == 108000
    c = g.centers()
    np.testing.assert_allclose(c[0], [-2.95, -2.95, 0.05])
    np.testing.assert_allclose(c[1], [-2.95, -2.95, 0.15])   # z varies fastest
    np.testing.assert_allclose(c[30], [-2.95, -2.85, 0.05])
    np.testing.assert_allclose(c[-1], [2.95, 2.95, 2.95])
    np.testing.assert_allclose(g.centers(100, 105), c[100:105])


def test_index_of_round_trip_and_outside():
    g = GridSpec([0.0, 0.0, 0.0], [1.0, 2.0, 0.5], 0.25)
    c = g.centers()
    np.testing.assert_array_equal(g.index_of(c), np.arange(g.n_cells))
    assert g.index_of([1.0, 2.0, 0.5]) == g.n_cells - 1      # upper boundary -> last cell
    np.testing.assert_array_equal(g.index_of([[1.01, 0, 0], [-0.01, 0, 0], [np.nan, 0, 0]]), [-1, -1, -1])


def test_two_d_grid_is_one_layer():
    g = GridSpec([-1.0, -1.0, 1.2], [1.0, 1.0, 1.2], 0.5)
    assert g.shape == (4, 4, 1) and g.is_2d
    np.testing.assert_allclose(g.centers()[:, 2], 1.2)
    assert g.index_of([0.1, 0.1, 1.3]) >= 0
    assert g.index_of([0.1, 0.1, 1.5]) == -1


@pytest.mark.parametrize('lo, hi, res, msg', [
    ([0, 0, 0], [1, 1, 1], 0.0, 'resolution'),
    ([0, 0, 0], [1, 1, 1], -0.1, 'resolution'),
    ([0, 0, 1], [1, 1, 0], 0.1, 'below min z'),
    ([0, 0, 0], [1, 0.95, 1], 0.1, 'whole number'),
    ([0, 0], [1, 1], 0.1, '3-vectors'),
    ([0, 0, np.nan], [1, 1, 1], 0.1, 'finite'),
    # found by bench/fuzz_conversions.py: these used to escape as OverflowError
    ([0, 0, 0], [1.797693134862316e+307, 1, 1], 1.0, 'more than any grid can hold'),
    ([-1.7e308, 0, 0], [1.7e308, 1, 1], 1.0, 'overflows'),
    ([0, 0, 0], [1, 1, 1], 1e-300, 'more than any grid can hold'),
])
def test_validation_errors(lo, hi, res, msg):
    with pytest.raises(ValueError, match=msg):
        GridSpec(lo, hi, res)


def test_memory_estimate_scales_with_pairs():
    g = GridSpec([-3.0, -3.0, 0.0], [3.0, 3.0, 3.0], 0.05)
    assert g.n_cells == 864000
    m28 = g.memory_bytes(28)
    assert m28 - g.memory_bytes(0) == 864000 * 28 * 4
    assert 50e6 < m28 < 500e6
