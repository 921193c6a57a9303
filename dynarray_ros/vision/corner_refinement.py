# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The edge fit of a marker's corners: lines through half-level edge crossings, intersected.

OpenCV's contour corners lie on the centres of the boundary pixels of the thresholded blob, about 0.5 px
inside the true black square, so the square is measured too small and distances come out short.  The edge
fit samples intensity profiles across each side, finds where each profile crosses half-way between the
local black and white levels (the physical edge for a symmetric blur), fits a line per side and
intersects adjacent lines.  The pattern fit (:mod:`.pattern_fit`) starts from these corners.

Pixel convention: OpenCV's, the centre of the top-left pixel is (0, 0).
"""

import cv2
import numpy as np

from dynarray_ros.vision.marker_quad import NEXT_CORNER, PREV_CORNER

# a side shorter than this has too few pixels for a line fit, px
MIN_SIDE_PX = 4.0
# profiles reach this far either side of the edge, bit cells: within the black border cell and the
# white margin, clear of the data bits
PROFILE_HALF_CELLS = 0.8
# spacing of the samples along a profile, px (4 per pixel: the crossing is interpolated linearly)
PROFILE_STEP_PX = 0.25
# one profile per this much side, px, and at least MIN_PROFILES per side
PROFILE_SPACING_PX = 1.5
MIN_PROFILES = 6
# the profiles cover this span of each side (fractions): near the corners the two sides' blur overlaps
SIDE_SPAN = (0.12, 0.88)
# pixels around the crop beyond the profiles' reach, px (the bilinear samples' neighbours)
CROP_MARGIN_PX = 4
# a side needs this many edge crossings for its line
MIN_EDGE_POINTS = 3
# edge points beyond this many robust sigmas (1.4826 MAD) from the first line are refitted without,
# but a point within MIN_OUTLIER_GATE_PX always stays (exact renders have a MAD of ~0)
OUTLIER_SIGMAS = 3.0
MIN_OUTLIER_GATE_PX = 0.2
# adjacent sides this close to parallel (|sin| of their angle) give no corner
MIN_SIDE_SINE = 1e-9
# a refined corner may move at most max(MAX_MOVE_PX, MAX_MOVE_SIDES x mean side) from its start
MAX_MOVE_PX = 2.0
MAX_MOVE_SIDES = 0.15


def refine_corners_edge(gray, corners, n_cells, iterations=2, min_contrast=8.0):
    """
    Unbiased square corners from half-level edge crossings.

    Parameters
    ----------
    gray : ndarray, shape (h, w), uint8 or float
        The image.
    corners : array_like, shape (4, 2)
        Initial corners, px, within about one bit cell of the truth.
    n_cells : int
        Bit cells across the marker including its black border (e.g. 8 for AprilTag 36h11, 6 for 4x4).
    iterations : int
        Line-fit passes (each re-centres the profiles on the corners of the pass before).
    min_contrast : float
        Minimum black/white difference of a profile, grey levels.

    Returns
    -------
    ndarray, shape (4, 2)
        Refined corners, px; the input corners when the fit is not trustworthy (too few edge points,
        degenerate lines, or a move larger than ``max(2 px, 15 % of a side)``).

    """
    start = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    sides0 = np.linalg.norm(start - start[NEXT_CORNER], axis=1)
    if sides0.min() < MIN_SIDE_PX or not np.all(np.isfinite(start)):
        return start
    reach = max(PROFILE_HALF_CELLS * sides0.max() / n_cells, 1.0)
    box = _crop_box(start, int(np.ceil(reach)) + CROP_MARGIN_PX, np.shape(gray)[:2])
    if box is None:
        return start
    x0, y0, x1, y1 = box
    img = np.asarray(gray[y0:y1, x0:x1], dtype=np.float32)
    origin = np.array([x0, y0], dtype=np.float64)
    c = start - origin
    k = max(int(sides0.max() / PROFILE_SPACING_PX), MIN_PROFILES)
    n_s = 2 * int(np.ceil(reach / PROFILE_STEP_PX)) + 1
    unit = np.linspace(-1.0, 1.0, n_s)
    frac_t = np.linspace(SIDE_SPAN[0], SIDE_SPAN[1], k)
    max_move = max(MAX_MOVE_PX, MAX_MOVE_SIDES * float(sides0.mean()))
    for _ in range(max(1, int(iterations))):
        crossings = _edge_crossings(img, c, n_cells, unit, frac_t, min_contrast)
        if crossings is None:
            return start
        edge, ok = crossings
        count = ok.sum(axis=1)
        if count.min() < MIN_EDGE_POINTS:
            return start
        new = _side_intersections(*_fit_sides(edge, ok, count))
        if new is None or np.abs(new + origin - start).max() > max_move:
            return start
        c = new
    return c + origin


def _crop_box(quad, pad, shape):
    """Integer box (x0, y0, x1, y1) around ``quad`` (4, 2) px, ``pad`` px wider, inside ``shape``; or None."""
    h, w = shape
    x0 = max(int(np.floor(quad[:, 0].min())) - pad, 0)
    y0 = max(int(np.floor(quad[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(quad[:, 0].max())) + pad + 1, w)
    y1 = min(int(np.ceil(quad[:, 1].max())) + pad + 1, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    return x0, y0, x1, y1


def _edge_crossings(img, c, n_cells, unit, frac_t, min_contrast):
    """
    Half-level crossings of the profiles across the four sides of ``c`` (4, 2) px.

    ``unit`` (n_s,) are the sample positions along a profile in [-1, 1] (inside to outside), ``frac_t``
    (k,) the profiles' positions along a side.  Returns the crossings (4, k, 2) px and which are usable
    (4, k) bool, or None when a side is shorter than ``MIN_SIDE_PX``.
    """
    k, n_s = len(frac_t), len(unit)
    a = c
    b = c[NEXT_CORNER]
    d = b - a
    side = np.linalg.norm(d, axis=1)
    if side.min() < MIN_SIDE_PX:
        return None
    d = d / side[:, None]
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    outward = np.einsum('ij,ij->i', 0.5 * (a + b) - c.mean(axis=0), n) < 0
    n[outward] *= -1.0
    half = np.maximum(PROFILE_HALF_CELLS * side / n_cells, 1.0)
    s = half[:, None] * unit[None, :]                                   # (4, n_s)
    t = side[:, None] * frac_t[None, :]                                 # (4, k)
    pts = (a[:, None, None, :] + t[:, :, None, None] * d[:, None, None, :]
           + s[:, None, :, None] * n[:, None, None, :])                 # (4, k, n_s, 2)
    prof = cv2.remap(img, pts[..., 0].reshape(4 * k, n_s).astype(np.float32),
                     pts[..., 1].reshape(4 * k, n_s).astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float64).reshape(4, k, n_s)
    inner = unit <= 0
    lo = prof[:, :, inner].min(axis=2)
    hi = prof[:, :, ~inner | (unit == 0)].max(axis=2)
    mid = 0.5 * (lo + hi)
    above = prof >= mid[..., None]
    rising = ~above[..., :-1] & above[..., 1:]
    # the rising crossing nearest the profile's centre
    centre_dist = np.abs(0.5 * (unit[:-1] + unit[1:]))
    dist = np.where(rising, centre_dist[None, None, :], np.inf)
    j = np.argmin(dist, axis=2)                                          # (4, k)
    jd = np.take_along_axis(dist, j[..., None], axis=2)[..., 0]
    ok = np.isfinite(jd) & (hi - lo >= min_contrast)
    p0 = np.take_along_axis(prof, j[..., None], axis=2)[..., 0]
    p1 = np.take_along_axis(prof, (j + 1)[..., None], axis=2)[..., 0]
    f = (mid - p0) / np.maximum(p1 - p0, 1e-9)
    s0 = np.take_along_axis(s, j, axis=1)
    s1 = np.take_along_axis(s, j + 1, axis=1)
    sc = s0 + f * (s1 - s0)
    edge = a[:, None, :] + t[..., None] * d[:, None, :] + sc[..., None] * n[:, None, :]   # (4, k, 2)
    return edge, ok


def _fit_sides(edge, ok, count):
    """
    Lines (centroids (4, 2), unit directions (4, 2)) through the usable crossings of each side.

    The four sides at once: a line fit, then once more without the outliers (corners of clutter, bits)
    where at least ``MIN_EDGE_POINTS`` remain.
    """
    m, u = _fit_lines(edge, ok)
    resid = np.abs((edge[..., 0] - m[:, :1]) * -u[:, 1:] + (edge[..., 1] - m[:, 1:]) * u[:, :1])
    gate = np.maximum(OUTLIER_SIGMAS * 1.4826 * _masked_median(resid, ok, count), MIN_OUTLIER_GATE_PX)
    keep = ok & (resid <= gate[:, None])
    n_keep = keep.sum(axis=1)
    again = (n_keep >= MIN_EDGE_POINTS) & (n_keep < count)
    if np.any(again):
        m2, u2 = _fit_lines(edge, keep)
        m[again], u[again] = m2[again], u2[again]
    return m, u


def _side_intersections(m, u):
    """Corner ``i`` (4, 2) px where side ``i - 1`` meets side ``i``; None for (nearly) parallel sides."""
    p1, d1, p2, d2 = m[PREV_CORNER], u[PREV_CORNER], m, u
    det = d2[:, 0] * d1[:, 1] - d1[:, 0] * d2[:, 1]
    if np.abs(det).min() < MIN_SIDE_SINE:
        return None
    dq = p2 - p1
    return p1 + ((d2[:, 0] * dq[:, 1] - dq[:, 0] * d2[:, 1]) / det)[:, None] * d1


def _fit_lines(points, mask):
    """
    Total-least-squares lines through the masked points of each row.

    ``points`` (r, k, 2), ``mask`` (r, k) bool (>= 2 per row): centroids (r, 2) and unit directions (r, 2).
    """
    w = mask.astype(np.float64)
    cnt = w.sum(axis=1)
    pts = np.where(mask[..., None], points, 0.0)
    m = pts.sum(axis=1) / cnt[:, None]
    q = (pts - m[:, None, :]) * w[..., None]
    sxx = np.einsum('ij,ij->i', q[..., 0], q[..., 0])
    syy = np.einsum('ij,ij->i', q[..., 1], q[..., 1])
    sxy = np.einsum('ij,ij->i', q[..., 0], q[..., 1])
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return m, np.stack([np.cos(theta), np.sin(theta)], axis=1)


def _masked_median(values, mask, count):
    """Median (r,) of the masked entries of each row of ``values`` (r, k); ``count`` (r,) >= 1 of them."""
    v = np.sort(np.where(mask, values, np.inf), axis=1)
    rows = np.arange(len(v))
    lo = v[rows, (count - 1) // 2]
    hi = v[rows, count // 2]
    return 0.5 * (lo + hi)
