# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Decoding small candidate squares that OpenCV's bit sampling misreads, and their border contrast.

At 1.5-2.5 px per bit a pixel mixes several cells and sampling cell centres misreads bits.
:func:`decode_quad_model` models every pixel around the quad as a blurred mix of the cells it overlaps and
solves for the cell levels instead.  :func:`border_contrast` is the cheap test run first: a marker has a
dark border inside the quad and a bright margin outside.

Pixel convention: OpenCV's, the centre of the top-left pixel is (0, 0).
"""

import functools

import cv2
import numpy as np

from dynarray_ros.vision.corner_refinement import refine_corners_edge

# the pixel window reaches this far beyond the marker, cells: its one-cell margin and the blur
WINDOW_CELLS = 1.5
# pixels up to this far beyond the marker, cells, enter the fit (the margin cell and its blur)
USE_CELLS = 1.2
# a window beyond this many pixels is no small tag (and the model's cost grows with the area)
MAX_WINDOW_PX = 40000
# pulls the level of a cell that no pixel constrains to the mean level
CELL_RIDGE = 1e-3
# channels blurred per OpenCV call (it filters at most 512 at once)
BLUR_CHANNELS = 256
# a marker sits in a white margin; a square of texture inside a bigger pattern does not: at least this
# fraction of the margin cells must read white
MIN_WHITE_MARGIN = 0.75


@functools.lru_cache(maxsize=16)
def _border_rings(n_cells):
    """Sample points (3, 2 r) in grid cells half a cell inside, then half a cell outside the quad's sides."""
    n = float(n_cells)
    u = np.linspace(0.25, n - 0.25, 4 * n_cells)
    rings = []
    for off in (0.5, -0.5):  # inside, outside
        lo, hi = np.full_like(u, off), np.full_like(u, n - off)
        sides = [np.stack([u, lo]), np.stack([u, hi]), np.stack([lo, u]), np.stack([hi, u])]
        rings.append(np.concatenate(sides, axis=1))
    P = np.vstack([np.concatenate(rings, axis=1), np.ones(2 * rings[0].shape[1])])
    P.flags.writeable = False
    return P


def _cell_grid(n):
    """Return the marker's corners in grid cells (4, 2) float32, ``Detection`` order."""
    return np.array([[0, 0], [n, 0], [n, n], [0, n]], dtype=np.float32)


def border_contrast(gray, quad, n_cells):
    """Median grey level half a cell outside the quad (4, 2) px minus half a cell inside (its border)."""
    H = cv2.getPerspectiveTransform(_cell_grid(float(n_cells)),
                                    np.asarray(quad, dtype=np.float32)).astype(np.float64)
    P = _border_rings(int(n_cells))
    U = H @ P
    x = (U[0] / U[2]).astype(np.float32)[None]
    y = (U[1] / U[2]).astype(np.float32)[None]
    v = cv2.remap(gray, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64).ravel()
    half = P.shape[1] // 2
    return float(np.median(v[half:]) - np.median(v[:half]))


def decode_quad_model(gray, quad, dictionary, n_cells, error_correction_rate=0.6,
                      blur_sigmas_px=(0.8, 0.5, 1.2), border_error_rate=0.35, min_contrast=16.0,
                      supersample=4):
    """
    Decode a candidate square by fitting a blurred model of its bit cells to the pixels.

    The intensity of every pixel around the quad is modelled as ``sum_c u_c A_c(x)``: ``A_c`` is the
    area fraction of cell ``c`` (a bit, a border cell or a cell of the one-cell margin around the marker)
    inside the pixel, blurred by a Gaussian of ``blur_sigmas_px``, and ``u_c`` the unknown grey level of
    the cell, found by (slightly regularised) least squares.  The cell levels are thresholded half-way
    between the black border and the white margin; at least 75 % of the margin cells must read white
    (rejects squares of texture inside larger patterns), and the bits are decoded with OpenCV's hard
    rule.

    Parameters
    ----------
    gray : ndarray, shape (h, w), uint8
        The image.
    quad : array_like, shape (4, 2)
        Candidate corners, px, clockwise in the image (as OpenCV returns them).
    dictionary : cv2.aruco.Dictionary
        Dictionary to identify the bits in.
    n_cells : int
        Cells across the marker including its black border.
    error_correction_rate : float
        Fraction of the dictionary's correctable bits accepted.
    blur_sigmas_px : tuple of float
        Blur hypotheses, px; the first is tried alone, the others when it does not decode (the better
        fitting of them is used).
    border_error_rate : float
        Fraction of border cells allowed to read white.
    min_contrast : float
        Minimum white-margin minus black-border level, grey levels.
    supersample : int
        Sub-samples per pixel side for the area fractions.

    Returns
    -------
    (int, ndarray (4, 2)) or None
        Marker id and its corners (edge-refined, rotated into OpenCV's marker order), or None.

    """
    q = refine_corners_edge(gray, quad, n_cells)
    n = int(n_cells)
    model = CellModel.around(gray, q, n, int(supersample))
    if model is None:
        return None
    rules = (dictionary, error_correction_rate, border_error_rate, min_contrast)
    sigmas = list(blur_sigmas_px)
    found = read_marker(model.levels(sigmas[0])[1], q, *rules)
    if found is None and len(sigmas) > 1:
        found = read_marker(min((model.levels(sg) for sg in sigmas[1:]), key=lambda x: x[0])[1], q, *rules)
    return found


class CellModel:
    """
    The pixels around a candidate quad as a linear mix of its cells' grey levels.

    ``frac`` (bh, bw, k) are the area fractions of the ``k = m^2 + 1`` labels (the ``m = n + 2`` cells of
    the marker and its margin, row-major, then everything further out) in each pixel of the window,
    ``use`` (bh bw,) bool the pixels that enter the fit and ``obs`` (u,) their values.
    """

    def __init__(self, frac, use, obs, m):
        self.frac = frac
        self.use = use
        self.obs = obs
        self.obs32 = obs.astype(np.float32)
        self.m = m

    @classmethod
    def around(cls, gray, q, n, supersample):
        """Build the model of the window around corners ``q`` (4, 2) px; None for a degenerate quad."""
        src = _cell_grid(n)
        try:
            H = cv2.getPerspectiveTransform(src, q.astype(np.float32)).astype(np.float64)
            Hi = cv2.getPerspectiveTransform(q.astype(np.float32), src).astype(np.float64)
        except cv2.error:
            return None
        a, b = -WINDOW_CELLS, n + WINDOW_CELLS
        r = H @ np.array([[a, a, 1.0], [b, a, 1.0], [b, b, 1.0], [a, b, 1.0]]).T
        if not np.all(r[2] * np.sign(r[2, 0]) > 1e-9):  # the margin crosses the horizon: a degenerate quad
            return None
        r = (r[:2] / r[2]).T
        h, w = gray.shape
        x0, x1 = int(max(np.floor(r[:, 0].min()) - 1, 0)), int(min(np.ceil(r[:, 0].max()) + 2, w))
        y0, y1 = int(max(np.floor(r[:, 1].min()) - 1, 0)), int(min(np.ceil(r[:, 1].max()) + 2, h))
        bw, bh = x1 - x0, y1 - y0
        if bw < 4 or bh < 4 or bw * bh > MAX_WINDOW_PX:
            return None
        m = n + 2
        frac = _cell_fractions(Hi, x0, y0, bw, bh, supersample, n, m * m + 1)
        PX, PY = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
        P = Hi @ np.stack([PX.ravel(), PY.ravel(), np.ones(PX.size)])
        with np.errstate(divide='ignore', invalid='ignore'):
            px, py = P[0] / P[2], P[1] / P[2]
        use = (px > -USE_CELLS) & (px < n + USE_CELLS) & (py > -USE_CELLS) & (py < n + USE_CELLS)
        obs = gray[y0:y1, x0:x1].astype(np.float64).ravel()[use]
        return cls(frac, use, obs, m)

    def levels(self, sigma):
        """Fit the cell levels under blur ``sigma`` px; return the mean squared residual and the k levels."""
        bh, bw, k = self.frac.shape
        blurred = [cv2.GaussianBlur(np.ascontiguousarray(self.frac[..., j:j + BLUR_CHANNELS]), (0, 0), sigma)
                   .reshape(bh, bw, -1) for j in range(0, k, BLUR_CHANNELS)]
        blurred = blurred[0] if len(blurred) == 1 else np.concatenate(blurred, axis=2)
        A = np.ascontiguousarray(blurred.reshape(-1, k)[self.use], dtype=np.float32)
        # OpenCV's gemm: numpy's threaded BLAS is much slower for this product on a busy machine
        AtA = cv2.gemm(A, A, 1.0, None, 0.0, flags=cv2.GEMM_1_T).astype(np.float64) + CELL_RIDGE * np.eye(k)
        Atb = (A.T @ self.obs32).astype(np.float64) + CELL_RIDGE * float(self.obs.mean())
        ok, u = cv2.solve(AtA, Atb.reshape(-1, 1), flags=cv2.DECOMP_CHOLESKY)
        if not ok:
            return np.inf, np.full(k, np.nan)
        u = u.ravel()
        return float(np.mean((A @ u.astype(np.float32) - self.obs32) ** 2)), u


@functools.lru_cache(maxsize=16)
def _margin_and_border(m):
    """Masks (m, m) bool of the white margin cells and of the black border cells of a marker grid."""
    ring = np.zeros((m, m), dtype=bool)
    ring[[0, -1], :] = True
    ring[:, [0, -1]] = True
    border = np.zeros((m, m), dtype=bool)
    border[1:-1, 1:-1] = True
    border[2:-2, 2:-2] = False
    ring.flags.writeable = border.flags.writeable = False
    return ring, border


def read_marker(u, q, dictionary, error_correction_rate, border_error_rate, min_contrast):
    """
    Identify the cell levels ``u`` (k,) of the quad ``q`` (4, 2) px: (id, corners in marker order) or None.

    The levels are thresholded half-way between the black border and the white margin; the border may
    have ``border_error_rate`` white cells, the margin must be mostly white, the bits must decode.
    """
    if not np.all(np.isfinite(u)):
        return None
    m = int(round(np.sqrt(len(u) - 1)))
    ring, border = _margin_and_border(m)
    cells = u[:m * m].reshape(m, m)
    black, white = float(np.median(cells[border])), float(np.median(cells[ring]))
    if white - black < min_contrast:
        return None
    bits = (cells > 0.5 * (black + white)).astype(np.uint8)
    if bits[border].sum() > int(border_error_rate * (4 * (m - 2) - 4)):
        return None
    if bits[ring].mean() < MIN_WHITE_MARGIN:
        return None
    inner = np.ascontiguousarray(bits[2:-2, 2:-2])
    ok, mid, rot = dictionary.identify(inner, float(error_correction_rate))
    if not ok:
        return None
    return int(mid), np.roll(q, -((4 - int(rot)) % 4), axis=0)


def _cell_fractions(Hi, x0, y0, bw, bh, ss, n, k):
    """
    Area fraction (bh, bw, k) float32 of every pixel of the box inside each cell of the marker grid.

    ``Hi`` (3, 3) maps image px to grid cells; the cells are the (n + 2)^2 of the marker with its one-cell
    margin (row-major), then one label for everything further out.  ``ss`` x ``ss`` samples per pixel.
    """
    m = n + 2
    # the samples laid out (pixel row, pixel column, sub-row, sub-column): no transpose to group them
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    sx = (x0 + np.arange(bw))[None, :, None, None] + sub[None, None, None, :]
    sy = (y0 + np.arange(bh))[:, None, None, None] + sub[None, None, :, None]
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):  # beyond the horizon: NaN/inf
        wg = Hi[2, 0] * sx + Hi[2, 1] * sy + Hi[2, 2]
        gx = (Hi[0, 0] * sx + Hi[0, 1] * sy + Hi[0, 2]) / wg
        gy = (Hi[1, 0] * sx + Hi[1, 1] * sy + Hi[1, 2]) / wg
        inside = (gx >= -1) & (gx < n + 1) & (gy >= -1) & (gy < n + 1)
        lab = np.where(inside, (np.floor(gy) + 1.0) * m + np.floor(gx) + 1.0, float(m * m)).astype(np.int64)
    lab += (np.arange(bh * bw, dtype=np.int64) * k).reshape(bh, bw, 1, 1)
    # counts of ss^2 samples: exact in float32, and so is the division by a power of two or not
    counts = np.bincount(lab.ravel(), minlength=bh * bw * k).astype(np.float32)
    return (counts / np.float32(ss * ss)).reshape(bh, bw, k)
