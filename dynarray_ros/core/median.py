# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The median of a sample, equal to ``numpy.median`` and several times cheaper on the per-packet samples.

``numpy.median`` partitions around both middle elements and checks for NaN; the fusion takes the median
of about 8 000 likelihood values on every packet (the evidence grid's background level, the packet
statistics), where that costs about 0.1 ms.  `median` partitions once around the upper middle element
and takes the lower one as the largest element before it: the same two elements, averaged the same way
(in the array's dtype), so the result is identical.
"""

import numpy as np


def median(values) -> float:
    """
    Return the median of ``values`` (array_like, any shape, read flat) as a float.

    NaN for an empty sample and for a sample holding a NaN, as ``numpy.median`` gives.
    """
    a = np.asarray(values).ravel()
    n = a.size
    if n == 0:
        return float('nan')
    half = n // 2
    part = np.partition(a, half)
    if n % 2:
        middle = part[half]
    else:
        middle = np.mean(np.array([part[:half].max(), part[half]], dtype=part.dtype))
    if np.isnan(part[half:].max()):  # NaN sorts after every number: numpy.median gives NaN
        return float('nan')
    return float(middle)
