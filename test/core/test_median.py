# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.median: the same value as numpy.median."""

import numpy as np

from dynarray_ros.core.median import median


def test_median_equals_numpy_median_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 11, 12, 8307, 8308):
        for dtype in (np.float32, np.float64):
            for _ in range(50):
                a = (rng.normal(size=n) * rng.uniform(0.1, 10.0)).astype(dtype)
                assert median(a) == float(np.median(a)), (n, dtype)
    ties = np.array([1.0, 2.0, 2.0, 2.0, 5.0, 7.0], dtype=np.float32)
    assert median(ties) == float(np.median(ties)) == 2.0
    strided = rng.normal(size=108_000).astype(np.float32)[::13]
    assert median(strided) == float(np.median(strided))
    assert median(np.arange(12.0).reshape(3, 4)) == 5.5


def test_median_of_nothing_or_with_nan_is_nan():
    assert np.isnan(median([]))
    assert np.isnan(median([1.0, np.nan, 3.0]))
    assert np.isnan(median(np.array([np.nan, 1.0], dtype=np.float32)))
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.normal(size=101)
        a[rng.integers(0, 101)] = np.nan
        assert np.isnan(median(a)) and np.isnan(np.median(a))
