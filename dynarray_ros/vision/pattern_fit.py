# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The pattern fit of a decoded marker's corners: its blurred printed pattern fitted to the pixels.

On small tags (below ~40 px side, ~3 px per bit) the half-level edge fit (:mod:`.corner_refinement`) has
few pixels per side, and the bits next to the border pull its black level.  Here every pixel of the marker
and of ``margin_cells`` of its white quiet zone is modelled as ``W(x) (1 - M(x)) + B(x) M(x)``:

* ``M`` is the black-cell coverage of the known pattern through the homography of the four corners,
  blurred by a Gaussian of ``sigma`` (defocus, demosaic and pixel area together; separable along the
  marker axes, its local scale from the homography);
* ``W`` and ``B`` are white and black levels that vary linearly across the marker (lighting gradient),
  one pair of level planes per colour filter site when fitting raw Bayer samples.

The levels enter linearly and are solved inside a Gauss-Newton fit of the 8 corner coordinates and
``log sigma`` (variable projection).  A second fit leaves out gross outliers and every third of a side's
quiet zone that came out darker than the white of the bits (a neighbour's mount covering it).
docs/vision_accuracy.md has the measured corner accuracy against the edge fit.
"""

from dataclasses import dataclass
import math
from typing import List

import numpy as np
from scipy.optimize import least_squares
from scipy.special import ndtr

from dynarray_ros.vision.marker_quad import quad_side_px

# a side shorter than this leaves too few pixels to fit, px
MIN_SIDE_PX = 4.0
# a marker with fewer pixels than this many per cell is cut by the image border
MIN_PIXELS_PER_CELL = 4
# range of the fitted blur sigma, px: from a sharp sensor to a strong defocus
SIGMA_BOUNDS_PX = (0.2, 4.0)
# least-squares step scales: corners in px, log sigma
CORNER_SCALE_PX = 0.05
LOG_SIGMA_SCALE = 0.1
# least-squares stopping rules: the corners to about 1e-3 of their scale, at most 30 evaluations
LSQ_OPTIONS = dict(xtol=1e-3, ftol=1e-6, max_nfev=30)
# corner step of the finite-difference homography derivatives, px
HOMOGRAPHY_STEP_PX = 1e-5
# ridge of the per-site 6x6 level solve (cells no pixel constrains)
LEVEL_RIDGE = 1e-9
# the normal cdf is 1 (or < 1e-17) to float64 precision beyond this many sigmas
CDF_SATURATION = 8.5
# a residual beyond max(OUTLIER_MADS robust sigmas, OUTLIER_CONTRAST x the local contrast) is an outlier
OUTLIER_MADS = 5.0
OUTLIER_CONTRAST = 0.12
# a third of a side's quiet zone whose median residual is above this fraction of the contrast is
# darker than the white of the bits (covered): left out, if it has at least MIN_BAND_PIXELS
DARK_BAND_CONTRAST = 0.04
MIN_BAND_PIXELS = 3
# the second fit runs only when at most this fraction of the pixels is left out
MAX_OUTLIER_FRACTION = 0.35
# a corner this close to the move bound (fraction) did not converge inside it: not trusted
MOVE_BOUND_FRACTION = 0.95
# the fitted contrast must exceed the residual RMS this many times
MIN_CONTRAST_TO_RMS = 3.0


def refine_corners_model(image, corners, black_cells, margin_cells=0.5, sigma0_px=0.8, max_move_px=1.0,
                         min_contrast=8.0, return_info=False, channels=None, start_moves=None):
    """
    Corners of a decoded marker from a least-squares fit of its blurred printed pattern to the pixels.

    Given the raw samples of a Bayer sensor (``image`` the linearized mosaic, ``channels`` its filter
    sites), every site gets its own white and black levels, so the fit needs no demosaic and no white
    balance: a demosaic's interpolation is not a Gaussian blur and depends on the edge's phase against
    the 2-px colour grid, which leaves a size-dependent side bias in a fit of its output.

    Parameters
    ----------
    image : ndarray, shape (h, w), float or uint8
        Linear-light grey image (undo the camera gamma first), or a linearized raw Bayer mosaic with
        ``channels``.
    corners : array_like, shape (4, 2)
        Start corners, px (from ``refine_corners_edge``), in ``Detection`` order.
    black_cells : ndarray, shape (n, n), bool
        The printed pattern, border included (``dictionaries.marker_black_cells``).
    margin_cells : float
        Width of the quiet zone used, in bit cells (the print must be white that far out).
    sigma0_px : float
        Start blur, px.
    max_move_px : float
        Largest corner move accepted, px.
    min_contrast : float
        Smallest fitted white - black difference accepted, grey levels.
    return_info : bool
        Also return a dict with ``sigma`` (px), ``rms`` (grey levels), ``contrast``, ``outliers``
        (pixels left out of the second fit), ``accepted``.
    channels : ndarray of int, shape (h, w), optional
        Colour filter site of every pixel of ``image`` (``image_encoding.bayer_channel_index``): one pair
        of white/black level planes per site.  ``contrast`` is then the pixel-weighted mean over sites.
    start_moves : array_like, shape (4, 2), optional
        Corner moves (px, from ``corners``) the fit starts from, e.g. the last fit's correction of the
        same marker in the image before; zero when omitted.

    Returns
    -------
    ndarray, shape (4, 2)
        The fitted corners, px; the start corners when the fit is not trusted (a corner at the move
        bound, too little contrast, an inverted print, residuals above a third of the contrast).

    """
    c0 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    cells = np.asarray(black_cells, dtype=np.float64)
    info = {'sigma': float('nan'), 'rms': float('nan'), 'contrast': float('nan'), 'outliers': 0,
            'accepted': False}
    q = c0
    pixels = marker_pixels(image, c0, cells.shape[0], margin_cells, max_move_px, channels)
    if pixels is not None:
        model = PatternModel(pixels, cells, c0)
        try:
            sol, coef = _fit(model, sigma0_px, max_move_px, start_moves)
        except (np.linalg.LinAlgError, ValueError):
            sol = None
        if sol is not None:
            info.update(_fit_summary(model, sol, coef))
            if _trusted(sol.x, info, max_move_px, min_contrast):
                info['accepted'] = True
                q = (c0.ravel() + sol.x[:8]).reshape(4, 2)
    return (q, info) if return_info else q


@dataclass
class MarkerPixels:
    """
    The pixels a pattern fit uses, grouped by colour filter site.

    Attributes
    ----------
    P : ndarray, shape (m, 2)
        Pixel centres relative to ``centre``, px.
    obs : ndarray, shape (m,)
        Their values.
    uv0 : ndarray, shape (m, 2)
        Their marker-grid coordinates (cells) through the start corners.
    site : ndarray of int, shape (m,)
        Index of each pixel's filter site (0 .. n_sites - 1), ascending.
    site_count : ndarray, shape (n_sites,)
        Pixels per site.
    members : list of slice
        Each site's rows of the arrays above.
    centre : ndarray, shape (2,)
        Mean of the start corners, px.
    side : float
        Mean side of the start corners, px.

    """

    P: np.ndarray
    obs: np.ndarray
    uv0: np.ndarray
    site: np.ndarray
    site_count: np.ndarray
    members: List[slice]
    centre: np.ndarray
    side: float


def marker_pixels(image, c0, n, margin_cells, max_move_px, channels=None):
    """
    Collect the pixels of the marker with corners ``c0`` (4, 2) px and ``margin_cells`` of its quiet zone.

    ``n`` counts the cells across the marker (border included).  Returns None when the start corners
    cannot be fitted (not finite, a side under ``MIN_SIDE_PX``, a degenerate quad, cut by the image
    border); raises ValueError when ``channels`` does not match the image.
    """
    img = np.asarray(image)
    side = quad_side_px(c0)
    if not np.all(np.isfinite(c0)) or side < MIN_SIDE_PX:
        return None
    pad = int(math.ceil(margin_cells * side / n + 2.0 * max_move_px)) + 2
    h, w = img.shape[:2]
    x0, y0 = max(int(np.floor(c0[:, 0].min())) - pad, 0), max(int(np.floor(c0[:, 1].min())) - pad, 0)
    x1 = min(int(np.ceil(c0[:, 0].max())) + pad + 1, w)
    y1 = min(int(np.ceil(c0[:, 1].max())) + pad + 1, h)
    centre = c0.mean(axis=0)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    P = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64) - centre
    obs = np.asarray(img[y0:y1, x0:x1], dtype=np.float64).ravel()
    if channels is not None:
        chan = np.asarray(channels)
        if chan.shape[:2] != img.shape[:2]:
            raise ValueError('channels has shape %s but the image %s' % (chan.shape, img.shape))
        site = chan[y0:y1, x0:x1].ravel()
    else:
        site = np.zeros(len(obs), dtype=np.int64)
    try:
        H0 = _homography4(c0 - centre, _grid(n))
    except np.linalg.LinAlgError:
        return None
    uv0 = (P @ H0[:2, :2].T + H0[:2, 2]) / (P @ H0[2, :2] + H0[2, 2])[:, None]
    keep = np.all((uv0 >= -margin_cells) & (uv0 <= n + margin_cells), axis=1)
    P, obs, uv0 = P[keep], obs[keep], uv0[keep]
    if len(obs) < MIN_PIXELS_PER_CELL * n * n:
        return None
    sites, site = np.unique(site[keep], return_inverse=True)
    n_sites = len(sites)
    site_count = np.bincount(site, minlength=n_sites).astype(np.float64)
    if n_sites > 1:
        # the pixels grouped by site, so that each site's rows are one contiguous slice
        order = np.argsort(site, kind='stable')
        P, obs, uv0, site = P[order], obs[order], uv0[order], site[order]
    bounds = np.r_[0, np.cumsum(site_count).astype(np.int64)]
    members = [slice(int(bounds[j]), int(bounds[j + 1])) for j in range(n_sites)]
    return MarkerPixels(P, obs, uv0, site, site_count, members, centre, side)


def _grid(n):
    """Return the marker's corners in grid cells (4, 2), ``Detection`` order."""
    return np.array([[0.0, 0.0], [n, 0.0], [n, n], [0.0, n]])


class PatternModel:
    """
    Residuals and Jacobian of the blurred-pattern model of one marker, for ``least_squares``.

    Parameters ``p`` (9,): the 8 corner moves (px, from the start corners ``c0``) and ``log sigma`` (px).
    ``weights`` (m,) multiply the residuals (0 leaves a pixel out); assign a new array to change them.
    The last forward pass is kept: ``least_squares`` asks for the Jacobian at the point whose residuals
    it has just evaluated.
    """

    def __init__(self, pixels: MarkerPixels, cells: np.ndarray, c0: np.ndarray):
        self.pixels = pixels
        self.cells = cells
        self.n = cells.shape[0]
        self.c0 = c0
        self.grid = _grid(self.n)
        P = pixels.P
        self.X = P / pixels.side
        self.X1 = np.c_[np.ones(len(self.X)), self.X]
        self.edges = np.arange(self.n + 1, dtype=np.float64)
        self.P1T = np.ascontiguousarray(np.c_[P, np.ones(len(P))].T)
        self.steps = HOMOGRAPHY_STEP_PX * np.eye(8)
        self.eye6 = LEVEL_RIDGE * np.eye(6)
        self.n_sites = len(pixels.members)
        self.weights = np.ones(len(pixels.obs))
        self._A6 = np.empty((len(pixels.obs), 6))   # design matrix of the levels, rewritten every pass
        self._last = {}

    def geometry(self, q):
        """Return grid coordinates (m, 2) of the pixels, inverse homography (3, 3), its w (m,) at ``q``."""
        P = self.pixels.P
        Hi = _homography4(q.reshape(4, 2) - self.pixels.centre, self.grid)
        wq = P @ Hi[2, :2] + Hi[2, 2]
        return (P @ Hi[:2, :2].T + Hi[:2, 2]) / wq[:, None], Hi, wq

    def forward(self, p):
        """Evaluate the model at ``p``: dict with the residuals ``r`` (m,), levels ``coef`` and internals."""
        key = p.tobytes()
        if self._last.get('key') == key and self._last['wts'] is self.weights:
            return self._last
        wts, obs, X, A6 = self.weights, self.pixels.obs, self.X, self._A6
        q = self.c0.ravel() + p[:8]
        sigma = math.exp(p[8])
        uv, Hi, wq = self.geometry(q)
        # the per-edge arrays are laid out (axis, edge or cell, pixel): the long pixel axis innermost
        # keeps the slices along the edges contiguous
        U = np.ascontiguousarray(uv.T)                             # (2, m)
        # blur scale in cells along each marker axis (2, m): sigma times |d(u or v)/d(pixel)|
        s_ = np.hypot(Hi[:2, :1] - U * Hi[2, 0], Hi[:2, 1:2] - U * Hi[2, 1])
        s_ *= sigma
        s_ /= np.abs(wq)
        a_ = U[:, None, :] - self.edges[None, :, None]
        a_ /= s_[:, None, :]                                       # (2, n + 1, m): u and v to every edge
        F = _normal_cdf(a_)
        w_ = F[:, :-1] - F[:, 1:]                                  # cell weights along u, v (2, n, m)
        wu = w_[0]
        cv_ = self.cells.T @ w_[1]                                 # (n, m): rows summed with v weights
        Mb = np.einsum('ji,ji->i', cv_, wu)                        # black coverage
        A6[:, 0] = 1.0 - Mb                                        # white bits and quiet zone
        A6[:, 3] = Mb
        np.multiply(X, A6[:, :1], out=A6[:, 1:3])
        np.multiply(X, A6[:, 3:4], out=A6[:, 4:6])
        # one set of level planes per colour filter site (a single set for a grey image); the sites do
        # not share pixels, so the normal equations are block diagonal: one 6x6 solve per site
        Aw = A6 * wts[:, None]
        coef = np.empty(6 * self.n_sites)
        fitted = np.empty(len(obs))
        for j, sl in enumerate(self.pixels.members):
            cj = np.linalg.solve(Aw[sl].T @ A6[sl] + self.eye6, Aw[sl].T @ obs[sl])
            coef[6 * j:6 * j + 6] = cj
            fitted[sl] = A6[sl] @ cj
        r = fitted
        r -= obs
        r *= wts
        self._last = dict(key=key, wts=wts, q=q, U=U, s_=s_, a_=a_, wu=wu, cv_=cv_, coef=coef, r=r)
        return self._last

    def residuals(self, p):
        """Return the weighted residuals, shape (m,), grey levels, at ``p``."""
        return self.forward(p)['r']

    def levels(self, p):
        """Return the level planes (6 n_sites,) at ``p``: per site white (1, x, y), then black (1, x, y)."""
        return self.forward(p)['coef']

    def jacobian(self, p):
        """D r / d p (m, 9) with the levels held (variable projection, Kaufman's approximation)."""
        f = self.forward(p)
        q, U, s_, a_, wu, cv_ = (f[k] for k in ('q', 'U', 's_', 'a_', 'wu', 'cv_'))
        g = a_ * -0.5
        g *= a_
        np.exp(g, out=g)
        g /= math.sqrt(2.0 * math.pi)                              # the normal pdf at a_
        gd = g[:, :-1] - g[:, 1:]                                  # s * d w / d (u, v)
        # d/d log sigma: a = (u - e) / s  ->  d w / d log s = -(g(a_lo) a_lo - g(a_hi) a_hi)
        ga = g * a_
        sw = ga[:, 1:] - ga[:, :-1]
        cu_ = self.cells @ wu                                      # (n, m): columns summed with u weights
        cs = f['coef'].reshape(self.n_sites, 6)
        dl = cs[:, 3:] - cs[:, :3]
        level = np.empty(len(self.pixels.obs))                     # black - white
        for j, sl in enumerate(self.pixels.members):
            level[sl] = self.X1[sl] @ dl[j]
        dM_du = np.einsum('ji,ji->i', cv_, gd[0]) / s_[0]
        dM_dv = np.einsum('ji,ji->i', cu_, gd[1]) / s_[1]
        dM_ds = np.einsum('ji,ji->i', cv_, sw[0]) + np.einsum('ji,ji->i', cu_, sw[1])
        J = np.empty((len(self.pixels.obs), 9))
        # the geometry alone (no erf): cheap finite differences of uv, all 8 homographies in one solve
        Hk = _homographies4((q[None, :] + self.steps).reshape(8, 4, 2) - self.pixels.centre, self.grid)
        nk = Hk.transpose(1, 0, 2).reshape(24, 3) @ self.P1T      # (24, m): u, v, w numerators of each
        lw = level * self.weights
        eps = HOMOGRAPHY_STEP_PX
        du_ = nk[:8] / nk[16:]
        du_ -= U[:1]
        du_ *= lw * dM_du / eps
        dv_ = nk[8:16] / nk[16:]
        dv_ -= U[1:]
        dv_ *= lw * dM_dv / eps
        du_ += dv_
        J[:, :8] = du_.T
        J[:, 8] = lw * dM_ds
        return J


def _fit(model, sigma0_px, max_move_px, start_moves=None):
    """Fit ``model`` from the start corners, then once more without outliers: (OptimizeResult, levels)."""
    p0 = np.zeros(9)
    p0[8] = math.log(sigma0_px)
    lo = np.r_[np.full(8, -max_move_px), math.log(SIGMA_BOUNDS_PX[0])]
    hi = np.r_[np.full(8, max_move_px), math.log(SIGMA_BOUNDS_PX[1])]
    if start_moves is not None:
        # strictly inside the bounds, as least_squares requires
        p0[:8] = np.clip(np.ravel(start_moves), 0.5 * lo[:8], 0.5 * hi[:8])
    x_scale = np.r_[np.full(8, CORNER_SCALE_PX), LOG_SIGMA_SCALE]
    sol = least_squares(model.residuals, p0, jac=model.jacobian, bounds=(lo, hi), x_scale=x_scale,
                        **LSQ_OPTIONS)
    coef = model.levels(sol.x)
    # once more without gross outliers: a neighbour or its mount covering part of the quiet zone,
    # specular spots; they pull the sides by up to 0.5 px otherwise
    bad = _outliers(model, sol.fun, coef)
    if 0 < bad.sum() <= MAX_OUTLIER_FRACTION * len(model.pixels.obs):
        model.weights = (~bad).astype(np.float64)
        sol = least_squares(model.residuals, sol.x, jac=model.jacobian, bounds=(lo, hi), x_scale=x_scale,
                            **LSQ_OPTIONS)
        coef = model.levels(sol.x)
    return sol, coef


def _outliers(model, fun, coef):
    """Pixels (m,) bool to leave out: gross residuals ``fun`` and quiet-zone thirds darker than white."""
    px = model.pixels
    mad = 1.4826 * float(np.median(np.abs(fun)))
    site_contrast = np.abs(coef.reshape(model.n_sites, 6)[:, 0] - coef.reshape(model.n_sites, 6)[:, 3])
    contrast_px = np.maximum(site_contrast[px.site], 1e-9)
    bad = np.abs(fun) > np.maximum(OUTLIER_MADS * mad, OUTLIER_CONTRAST * contrast_px)
    # and without any third of a side's quiet zone that is darker than the white of the bits
    rel = fun / contrast_px
    for band in quiet_zone_thirds(px.uv0, model.n):
        if band.sum() >= MIN_BAND_PIXELS and float(np.median(rel[band])) > DARK_BAND_CONTRAST:
            bad |= band
    return bad


def quiet_zone_thirds(uv0, n):
    """Masks (12 of (m,) bool) of the pixels in each third of each side's quiet zone (grid coords ``uv0``)."""
    outside = np.any((uv0 < 0) | (uv0 > n), axis=1)
    du, dv = uv0[:, 0] - 0.5 * n, uv0[:, 1] - 0.5 * n
    sector = np.where(np.abs(du) >= np.abs(dv), np.where(du < 0, 0, 1), np.where(dv < 0, 2, 3))
    along = np.where(sector < 2, uv0[:, 1], uv0[:, 0]) * (3.0 / n)   # thirds of each side
    return [outside & (sector == k) & (np.clip(along.astype(int), 0, 2) == j)
            for k in range(4) for j in range(3)]


def _fit_summary(model, sol, coef):
    """``sigma`` px, ``rms`` and ``contrast`` grey levels, ``outliers`` (pixels left out) of a fit."""
    px = model.pixels
    wts = model.weights
    cs = coef.reshape(model.n_sites, 6)
    return dict(sigma=math.exp(sol.x[8]), rms=float(np.sqrt(np.sum(sol.fun ** 2) / max(wts.sum(), 1.0))),
                contrast=float(np.sum((cs[:, 0] - cs[:, 3]) * px.site_count) / len(px.obs)),
                outliers=int(len(px.obs) - wts.sum()))


def _trusted(x, info, max_move_px, min_contrast):
    """Whether the fitted parameters ``x`` (9,) and their summary ``info`` are believable."""
    return not (np.abs(x[:8]).max() > MOVE_BOUND_FRACTION * max_move_px
                or not info['contrast'] >= min_contrast
                or info['rms'] > info['contrast'] / MIN_CONTRAST_TO_RMS or not np.all(np.isfinite(x)))


def _normal_cdf(a):
    """Return the standard normal cdf of ``a`` (any shape), computed only where it is not saturated."""
    F = (a > 0).astype(np.float64)
    near = np.flatnonzero(np.abs(a) < CDF_SATURATION)   # flat take / put: cheaper than a boolean mask
    F.reshape(-1).put(near, ndtr(a.reshape(-1).take(near)))
    return F


def _homographies4(a, b):
    """
    Exact float64 homographies (k, 3, 3) mapping each set of 4 points ``a`` (k, 4, 2) onto ``b`` (4, 2).

    One batched 8x8 solve for all k (the fit's finite differences need 8 at a time).
    """
    x, y = a[..., 0], a[..., 1]
    u, v = b[:, 0], b[:, 1]
    A = np.zeros(a.shape[:-2] + (4, 2, 8))
    A[..., 0, 0], A[..., 0, 1], A[..., 0, 2] = x, y, 1.0
    A[..., 1, 3], A[..., 1, 4], A[..., 1, 5] = x, y, 1.0
    A[..., 0, 6], A[..., 0, 7] = -u * x, -u * y
    A[..., 1, 6], A[..., 1, 7] = -v * x, -v * y
    r = np.broadcast_to(b.reshape(8, 1), a.shape[:-2] + (8, 1))
    h = np.linalg.solve(A.reshape(a.shape[:-2] + (8, 8)), r)[..., 0]
    return np.concatenate([h, np.ones(h.shape[:-1] + (1,))], axis=-1).reshape(a.shape[:-2] + (3, 3))


def _homography4(a, b):
    """Exact float64 homography (3, 3) mapping the 4 points ``a`` (4, 2) onto ``b`` (4, 2)."""
    rows = []  # built from Python floats: cheaper than filling an 8x8 array row by row
    for (x, y), (u, v) in zip(np.asarray(a, dtype=np.float64).tolist(),
                              np.asarray(b, dtype=np.float64).tolist()):
        rows.append([x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y])
        rows.append([0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y])
    return np.append(np.linalg.solve(np.array(rows), np.ravel(b).astype(np.float64)), 1.0).reshape(3, 3)
