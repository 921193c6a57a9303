# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""A marker's image quadrilateral: corner order, side length and perimeter, an outward shift of its sides."""

import numpy as np

# the next and the previous corner of each corner of a quad (np.roll by -1 and +1 along axis 0)
NEXT_CORNER = np.array([1, 2, 3, 0])
PREV_CORNER = np.array([3, 0, 1, 2])


def offset_quad(corners: np.ndarray, delta_px: float) -> np.ndarray:
    """
    Move every side of a quadrilateral outward by ``delta_px`` along its normal (negative: inward).

    This is the correction of a segmentation boundary that sits ``-delta_px`` inside the true edge (the
    paper's threshold effect: a gamma-encoded, blurred edge crosses half-way between black and white on the
    dark side of the physical edge).

    Parameters
    ----------
    corners : ndarray, shape (4, 2)
        Quadrilateral corners in order (either direction), px.
    delta_px : float
        Outward shift of every side, px.

    Returns
    -------
    ndarray, shape (4, 2)
        Intersections of the shifted sides, px.

    """
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    if delta_px == 0.0:
        return c.copy()
    centre = c.mean(axis=0)
    lines = []
    for i in range(4):
        p, q = c[i], c[(i + 1) % 4]
        d = q - p
        n = np.array([d[1], -d[0]]) / max(np.hypot(d[0], d[1]), 1e-12)
        if np.dot(n, p - centre) < 0:
            n = -n
        lines.append((n, float(np.dot(n, p)) + delta_px))  # side: n . x = offset
    out = np.empty_like(c)
    for k in range(4):
        (n1, o1), (n2, o2) = lines[k - 1], lines[k]
        A = np.array([n1, n2])
        if abs(np.linalg.det(A)) < 1e-9:
            out[k] = c[k]
        else:
            out[k] = np.linalg.solve(A, [o1, o2])
    return out


def quad_side_px(corners: np.ndarray) -> float:
    """Mean side length of a quadrilateral ``(4, 2)`` px, px."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))


def quad_perimeter_px(corners: np.ndarray) -> float:
    """Perimeter of a quadrilateral ``(4, 2)`` px, px."""
    c = np.asarray(corners)
    return float(np.linalg.norm(c - c[NEXT_CORNER], axis=1).sum())


def side_offsets(corners: np.ndarray, true_corners: np.ndarray) -> np.ndarray:
    """
    Mean outward offset (4,) px of each side of ``corners`` (4, 2) px from the true side line.

    Side ``i`` joins corner ``i`` and ``i + 1`` of ``true_corners`` (4, 2) px; positive: the detected side
    lies outside the true square (the marker measured too large).  For bias studies on renders.
    """
    det = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    true = np.asarray(true_corners, dtype=np.float64).reshape(4, 2)
    centre = true.mean(axis=0)
    out = []
    for i in range(4):
        p, q = true[i], true[(i + 1) % 4]
        d = (q - p) / np.linalg.norm(q - p)
        n = np.array([d[1], -d[0]])
        n = n if n @ (p - centre) > 0 else -n
        out.append(0.5 * ((det[i] - p) @ n + (det[(i + 1) % 4] - p) @ n))
    return np.array(out)
