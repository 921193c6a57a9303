# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The simulator's camera: renders square fiducial markers at 3D poses as a real camera would image them.

Image formation, in linear light, then through the sensor:

1. Background: a static cluttered backdrop (smooth texture plus random shapes) or a given image.
2. Markers: each pixel is integrated over ``samples_per_pixel`` sub-pixel positions (an N-rooks pattern,
   so straight edges are resolved to 1/N px). Every sub-pixel position is undistorted through the lens model
   to a ray, intersected with each marker's plane, and the marker texture is sampled there (nearest printed
   cell: the print is piecewise constant). Nearest hit wins (depth order), so markers occlude each other.
   This is exact under lens distortion, unlike warping a marker bitmap with a homography.
3. Illumination: a linear gradient and vignetting multiply the radiance; ``exposure`` scales it; values
   saturate at 1.
4. Optics: defocus (Gaussian sigma or disc radius, px) and motion blur (line kernel, px).
5. Sensor: optional Bayer colour filter mosaic, shot noise (Poisson, via a full-well electron count) and read
   noise (Gaussian), gamma encoding, 8-bit quantisation; a mosaic is demosaiced as a camera driver would.

Marker frame (OpenCV IPPE_SQUARE convention): origin at the centre of the black square, x right, y up, z out
of the printed face; ``size`` is the side of the black square (m). Corner order: top-left (-s/2, s/2),
top-right (s/2, s/2), bottom-right (s/2, -s/2), bottom-left (-s/2, -s/2), the order of OpenCV's detector.
"""

from dataclasses import dataclass, field
import functools
from typing import Optional

import cv2
import numpy as np

from dynarray_ros.vision.camera_model import CameraModel
from dynarray_ros.vision.dictionaries import dictionary_size, get_dictionary, marker_black_cells
from dynarray_ros.vision.image_encoding import BAYER_PATTERNS, demosaic, mosaic_bgr
from dynarray_ros.vision.marker_pose import marker_object_points

# samples per chunk of the second (edge) pass: bounds its memory
EDGE_PASS_SAMPLES = 2_000_000
# points per side of the outline projected for a marker's pixel box, and the box's padding, px
OUTLINE_SAMPLES = 33
ROI_PAD_PX = 3
# an outline point nearer the camera plane than this (m) makes the box the whole image
MIN_OUTLINE_DEPTH_M = 1e-3
# a marker counts as visible with at least this fraction of its black square unoccluded
MIN_VISIBLE_FRACTION = 0.999


class RendererError(ValueError):
    """Raised for a scene the renderer cannot draw; the message names the problem."""


@dataclass
class MarkerPlacement:
    """One printed marker in the camera's view.

    Attributes
    ----------
    id : int
        Marker id in the dictionary.
    T_cam_marker : array_like (4, 4) or object with ``rotation`` (3, 3) and ``translation`` (3,)
        Pose of the marker frame in the camera optical frame (p_cam = R p_marker + t), metres.
    size : float
        Side of the black square (m).
    """

    id: int
    T_cam_marker: object
    size: float


@dataclass
class RenderOptions:
    """Scene, optics and sensor settings (all optional; the defaults give a clean, sharp gray-world image).

    Attributes
    ----------
    samples_per_pixel : int
        Sub-pixel samples of the first pass over every pixel a marker may cover, >= 1.
    edge_samples_per_pixel : int
        Samples of the second pass over pixels the first found mixed (and their neighbours): edges are
        integrated with these (89: coverage of an edge pixel within 0.025 px, 233: 0.01 px).
    quiet_zone : float
        Width of the white border around the black square, in marker cells.
    mount_margin : float
        Width (m) of the mount plate visible beyond the quiet zone; 0 for none.
    black, white, mount_albedo, back_albedo : float
        Linear reflectances of the print, the plate around it and the back of the plate.
    background : str
        ``'clutter'`` (random shapes over a smooth texture), ``'uniform'`` or ``'image'``
        (``background_image``).
    background_level : float
        Mean linear radiance of the uniform background / the clutter texture.
    background_image : ndarray (h, w, 3) uint8 or None
        Backdrop for ``background='image'`` (gamma-encoded sRGB-like 8-bit; linearised with ``gamma``).
    background_seed : int
        Seed of the clutter, separate from the noise generator so the backdrop is static across frames.
    n_clutter_shapes : int
        Number of random shapes in the clutter.
    exposure : float
        Multiplies the linear radiance.
    light_gradient : float
        Relative change of illumination across the image diagonal (0 = uniform).
    light_angle_deg : float
        Direction in which the illumination increases (image angle, degrees).
    vignetting : float
        Relative darkening at the image corners (0 = none).
    defocus_sigma_px : float
        Gaussian defocus blur sigma (px).
    defocus_disc_radius_px : float
        Disc (pillbox) defocus radius (px), applied after the Gaussian.
    motion_blur_px : float
        Length of a linear motion blur (px).
    motion_blur_angle_deg : float
        Direction of the motion blur in the image (degrees).
    bayer_pattern : str or None
        ``'rggb'``, ``'bggr'``, ``'gbrg'``, ``'grbg'`` to sample through a colour filter array.
    demosaic_method : str
        How the mosaic is turned back into colour (see ``image_encoding.demosaic``).
    channel_gain : tuple of 3 floats
        Sensor response of the (B, G, R) filters relative to the scene colour, applied before noise; a raw
        camera without on-chip white balance has e.g. (0.7, 1.0, 0.55), so neutral edges reach the
        demosaic as coloured patterns.
    full_well_electrons : float or None
        Shot noise: Poisson noise of a sensor with this many electrons at full scale; None for none.
    read_noise : float
        Gaussian read noise sigma as a fraction of full scale (e.g. 0.005).
    gamma : float
        Encoding gamma (output = linear ** (1 / gamma)); 1 for a linear camera.
    """

    samples_per_pixel: int = 13
    edge_samples_per_pixel: int = 89
    quiet_zone: float = 1.0
    mount_margin: float = 0.0
    black: float = 0.04
    white: float = 0.85
    mount_albedo: float = 0.3
    back_albedo: float = 0.3
    background: str = 'clutter'
    background_level: float = 0.35
    background_image: Optional[np.ndarray] = None
    background_seed: int = 0
    n_clutter_shapes: int = 40
    exposure: float = 1.0
    light_gradient: float = 0.0
    light_angle_deg: float = 0.0
    vignetting: float = 0.0
    defocus_sigma_px: float = 0.0
    defocus_disc_radius_px: float = 0.0
    motion_blur_px: float = 0.0
    motion_blur_angle_deg: float = 0.0
    bayer_pattern: Optional[str] = None
    demosaic_method: str = 'vng'
    channel_gain: tuple = (1.0, 1.0, 1.0)
    full_well_electrons: Optional[float] = None
    read_noise: float = 0.0
    gamma: float = 1.0


@dataclass
class RenderResult:
    """A rendered frame and its ground truth.

    Attributes
    ----------
    image_bgr : ndarray of uint8, shape (h, w, 3)
        What the camera delivers (demosaiced when a Bayer pattern was used).
    gray : ndarray of uint8, shape (h, w)
        Luminance of ``image_bgr``.
    bayer : ndarray of uint8, shape (h, w), or None
        The raw mosaic (encode as ``bayer_<pattern>8``) when ``bayer_pattern`` was set.
    true_corners : dict[int, ndarray (4, 2)]
        Distorted pixel coordinates of every front-facing marker's black-square corners (OpenCV order),
        including markers partly outside the image or occluded.
    visible_ids : list[int]
        Markers facing the camera with all four corners inside the image and at least 99.9 % of the black
        square unoccluded.
    visible_fraction : dict[int, float]
        Fraction of each marker's black square (its samples inside the image) that is not occluded.
    """

    image_bgr: np.ndarray
    gray: np.ndarray
    bayer: Optional[np.ndarray]
    true_corners: dict
    visible_ids: list
    visible_fraction: dict = field(default_factory=dict)


def _pose_matrix(T):
    """(R (3, 3), t (3,)) from a 4x4 matrix or a Transform-like object."""
    if hasattr(T, 'rotation') and hasattr(T, 'translation'):
        R = np.asarray(T.rotation, dtype=float)
        t = np.asarray(T.translation, dtype=float).ravel()
    else:
        M = np.asarray(T, dtype=float)
        if M.shape != (4, 4):
            raise RendererError('T_cam_marker must be a 4x4 matrix or have rotation/translation, got shape %s'
                                % (M.shape,))
        R, t = M[:3, :3], M[:3, 3]
    if R.shape != (3, 3) or t.shape != (3,) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise RendererError('T_cam_marker must hold a finite 3x3 rotation and 3-vector translation')
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise RendererError('T_cam_marker rotation is not a proper rotation matrix')
    return R, t


@functools.lru_cache(maxsize=256)
def marker_cells(dictionary_name, marker_id):
    """Return the printed cells of a marker, black border included: (cells, cells) bool, True = white.

    Row 0 is the top of the print (marker +y), column 0 its left (marker -x).
    """
    try:
        dictionary = get_dictionary(dictionary_name)
    except ValueError as exc:
        raise RendererError(str(exc)) from None
    n_markers = dictionary_size(dictionary)
    if not 0 <= int(marker_id) < n_markers:
        raise RendererError('marker id %r is not in %s (ids 0..%d)'
                            % (marker_id, dictionary_name, n_markers - 1))
    bits = ~marker_black_cells(dictionary, marker_id, dictionary.markerSize + 2)
    bits.flags.writeable = False
    return bits


@functools.lru_cache(maxsize=16)
def _lattice_offsets(n):
    """Sub-pixel offsets in (-0.5, 0.5)^2 of an n-point Fibonacci-type rank-1 lattice, (n, 2).

    Every x and every y occurs once (an N-rooks set) and, with the golden-ratio stride, the coverage of a
    straight edge at any angle is estimated with near-minimal error (233 points: <= 0.035 of a pixel).
    """
    if n <= 1:
        return np.zeros((1, 2), dtype=np.float32)
    stride = max(1, int(round(n / 1.6180339887)))
    while np.gcd(stride, n) != 1:
        stride += 1
    i = np.arange(n)
    out = np.stack([(i + 0.5) / n - 0.5, ((i * stride) % n + 0.5) / n - 0.5], axis=-1).astype(np.float32)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def _clutter(width, height, seed, level, n_shapes):
    """Draw the static cluttered backdrop in linear radiance, (h, w, 3) float32."""
    rng = np.random.default_rng(seed)
    low = rng.uniform(0.0, 1.0, (max(2, height // 40), max(2, width // 40), 3)).astype(np.float32)
    tex = cv2.resize(low, (width, height), interpolation=cv2.INTER_CUBIC)
    img = np.clip(level * (0.6 + 0.8 * tex), 0.0, 1.0)
    canvas = np.clip(img * 255.0, 0, 255).astype(np.uint8)
    for _ in range(int(n_shapes)):
        colour = tuple(int(c) for c in rng.uniform(0, 255, 3))
        kind = rng.integers(0, 4)
        cx, cy = int(rng.uniform(0, width) * 16), int(rng.uniform(0, height) * 16)
        s = int(rng.uniform(0.02, 0.15) * min(width, height) * 16)
        if kind == 0:
            box = cv2.boxPoints(((cx / 16, cy / 16), (s / 16, rng.uniform(0.3, 1.5) * s / 16),
                                 rng.uniform(0, 90)))
            cv2.fillPoly(canvas, [np.round(box * 16).astype(np.int32)], colour, cv2.LINE_AA, shift=4)
        elif kind == 1:
            cv2.circle(canvas, (cx, cy), s // 2, colour, -1, cv2.LINE_AA, shift=4)
        elif kind == 2:
            p2 = (int(cx + rng.uniform(-3, 3) * s), int(cy + rng.uniform(-3, 3) * s))
            cv2.line(canvas, (cx, cy), p2, colour, int(rng.integers(1, 6)), cv2.LINE_AA, shift=4)
        else:
            pts = np.array([[cx + rng.uniform(-1, 1) * s, cy + rng.uniform(-1, 1) * s] for _ in range(5)])
            cv2.fillPoly(canvas, [pts.astype(np.int32)], colour, cv2.LINE_AA, shift=4)
    out = canvas.astype(np.float32) / 255.0
    out.flags.writeable = False
    return out


def _background(camera, options):
    h, w = camera.height, camera.width
    if options.background == 'clutter':
        return _clutter(w, h, int(options.background_seed), float(options.background_level),
                        int(options.n_clutter_shapes)).copy()
    if options.background == 'uniform':
        return np.full((h, w, 3), options.background_level, dtype=np.float32)
    if options.background == 'image':
        img = options.background_image
        if img is None:
            raise RendererError("background='image' needs options.background_image")
        img = np.asarray(img)
        if img.ndim == 2:
            img = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_GRAY2BGR)
        if img.shape[:2] != (h, w):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        return (img.astype(np.float32) / 255.0) ** float(options.gamma)
    raise RendererError("unknown background %r ('clutter', 'uniform' or 'image')" % (options.background,))


def _illumination(camera, options):
    h, w = camera.height, camera.width
    if options.light_gradient == 0.0 and options.vignetting == 0.0:
        return None
    u = (np.arange(w, dtype=np.float32) - (w - 1) / 2.0) / np.hypot(w, h)
    v = (np.arange(h, dtype=np.float32) - (h - 1) / 2.0) / np.hypot(w, h)
    uu, vv = np.meshgrid(u, v)
    a = np.radians(options.light_angle_deg)
    light = 1.0 + options.light_gradient * (np.cos(a) * uu + np.sin(a) * vv)
    light *= 1.0 - options.vignetting * (uu * uu + vv * vv) / 0.25
    return np.clip(light, 0.0, None)[..., None].astype(np.float32)


def motion_kernel(length_px, angle_deg):
    """Normalised kernel of a uniform linear motion over ``length_px`` pixels at ``angle_deg``, 2D float32.

    The segment is integrated with bilinear splats, so a motion along a pixel axis does not blur across it.
    """
    length = float(length_px)
    n = int(np.ceil(length)) + 3
    n += 1 - n % 2
    k = np.zeros((n, n), np.float64)
    c = (n - 1) / 2.0
    s = (np.arange(max(16, int(length * 32))) + 0.5) / max(16, int(length * 32)) - 0.5
    a = np.radians(angle_deg)
    x, y = c + length * s * np.cos(a), c + length * s * np.sin(a)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy),
                        (1, 1, fx * fy)):
        np.add.at(k, (y0 + dy, x0 + dx), wgt)
    return (k / k.sum()).astype(np.float32)


def _blur(img, options):
    if options.defocus_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(options.defocus_sigma_px), borderType=cv2.BORDER_REFLECT)
    if options.defocus_disc_radius_px > 0:
        r = float(options.defocus_disc_radius_px)
        n = int(np.ceil(r)) * 2 + 3
        ss = 8  # supersampled disc so small radii are still round
        big = np.zeros((n * ss, n * ss), np.float32)
        c = (n * ss - 1) / 2.0
        yy, xx = np.mgrid[0:n * ss, 0:n * ss]
        big[(xx - c) ** 2 + (yy - c) ** 2 <= (r * ss) ** 2] = 1.0
        k = cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA)
        img = cv2.filter2D(img, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)
    if options.motion_blur_px > 0:
        img = cv2.filter2D(img, -1, motion_kernel(options.motion_blur_px, options.motion_blur_angle_deg),
                           borderType=cv2.BORDER_REFLECT)
    return img


def _marker_roi(camera, R, t, half_extent):
    """Pixel bounding box (x0, y0, x1, y1) exclusive of the marker's outline, or None if not in view."""
    s = np.linspace(-half_extent, half_extent, OUTLINE_SAMPLES)
    edge = np.concatenate([np.stack([s, np.full_like(s, half_extent)], -1),
                           np.stack([s, np.full_like(s, -half_extent)], -1),
                           np.stack([np.full_like(s, half_extent), s], -1),
                           np.stack([np.full_like(s, -half_extent), s], -1)])
    pts = edge @ R[:, :2].T + t
    w, h = camera.width, camera.height
    if np.all(pts[:, 2] <= 0):
        return None
    if np.any(pts[:, 2] <= MIN_OUTLINE_DEPTH_M):
        return 0, 0, w, h  # straddles the camera plane: test every pixel
    px = camera.project(pts)
    # a strongly distorted or wide camera: the outline's image is not its convex hull; pad generously
    x0 = int(np.floor(px[:, 0].min())) - ROI_PAD_PX
    y0 = int(np.floor(px[:, 1].min())) - ROI_PAD_PX
    x1 = int(np.ceil(px[:, 0].max())) + ROI_PAD_PX + 1
    y1 = int(np.ceil(px[:, 1].max())) + ROI_PAD_PX + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, y0, x1, y1


@dataclass
class _Prepared:
    marker: MarkerPlacement
    R: np.ndarray
    t: np.ndarray
    bits: np.ndarray
    half_sq: float
    half_quiet: float
    half_extent: float
    roi: Optional[tuple]


def _shade(rays, us, vs, offsets, prepared, opts):
    """Trace every sub-pixel sample of the pixels (us, vs) against all markers, nearest hit first.

    Returns value (m, K) float32 reflectance, owner (m, K) int16 marker index or -1 for background, and per
    marker the flat sample indices that landed on its front black square (for visibility statistics).
    """
    xy_all, jac_all, ok_all = rays
    m, n_s = us.size, offsets.shape[0]
    zbuf = np.full(m * n_s, np.inf, dtype=np.float32)
    value = np.zeros(m * n_s, dtype=np.float32)
    owner = np.full(m * n_s, -1, dtype=np.int16)
    square_samples = {}
    ox, oy = offsets[:, 0].astype(np.float32), offsets[:, 1].astype(np.float32)
    for k, p in enumerate(prepared):
        if p.roi is None:
            continue
        x0, y0, x1, y1 = p.roi
        sel = np.nonzero((us >= x0) & (us < x1) & (vs >= y0) & (vs < y1) & ok_all[vs, us])[0]
        if sel.size == 0:
            continue
        u, v = us[sel], vs[sel]
        c = xy_all[v, u]  # (s, 2) normalized ray of the pixel centre
        J = jac_all[v, u]  # (s, 2, 2) d(normalized) / d(pixel)
        R, t = p.R, p.t
        n = R[:, 2]
        nt = float(n @ t)
        rt = R.T @ t
        # With the ray d = (x, y, 1): depth = nt / (n.d) and the marker-plane point R^T (depth d - t) has
        # coordinates (a.d) / (n.d), a = nt R[:, i] - rt[i] n. Each dot product is affine in the sub-pixel
        # offset (d = c + J o), so per pixel three (alpha, beta) pairs suffice.
        coeffs = []
        for vec in (n, nt * R[:, 0] - rt[0] * n, nt * R[:, 1] - rt[1] * n):
            alpha = vec[0] * c[:, 0] + vec[1] * c[:, 1] + vec[2]
            beta = vec[0] * J[:, 0, :] + vec[1] * J[:, 1, :]  # (s, 2)
            coeffs.append((alpha.astype(np.float32), beta.astype(np.float32)))

        def affine(i):
            alpha, beta = coeffs[i]
            return alpha[:, None] + beta[:, 0:1] * ox + beta[:, 1:2] * oy

        den = affine(0)
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            inv = np.float32(1.0) / den
            qx = affine(1) * inv
            qy = affine(2) * inv
        depth_sign_ok = (inv * np.float32(nt)) > 0
        inside = depth_sign_ok & (np.abs(qx) <= p.half_extent) & (np.abs(qy) <= p.half_extent)
        idx = np.flatnonzero(inside)
        if idx.size == 0:
            continue
        qx, qy = qx.ravel()[idx], qy.ravel()[idx]
        depth = np.float32(nt) * inv.ravel()[idx]
        front = den.ravel()[idx] < 0
        cells = p.bits.shape[0]
        scale = cells / (2.0 * p.half_sq)
        col = np.floor((qx + p.half_sq) * scale).astype(np.intp)
        row = np.floor((p.half_sq - qy) * scale).astype(np.intp)
        in_sq = (col >= 0) & (col < cells) & (row >= 0) & (row < cells)
        in_quiet = (np.abs(qx) <= p.half_quiet) & (np.abs(qy) <= p.half_quiet)
        printed = p.bits[np.clip(row, 0, cells - 1), np.clip(col, 0, cells - 1)]
        val = np.where(in_sq, np.where(printed, np.float32(opts.white), np.float32(opts.black)),
                       np.where(in_quiet, np.float32(opts.white), np.float32(opts.mount_albedo)))
        val = np.where(front, val, np.float32(opts.back_albedo))
        gi = sel[idx // n_s] * n_s + idx % n_s  # flat index into this call's (m, K) buffers
        square_samples[k] = gi[in_sq & front]
        nearer = depth < zbuf[gi]
        gi = gi[nearer]
        zbuf[gi] = depth[nearer]
        value[gi] = val[nearer]
        owner[gi] = k
    return value.reshape(m, n_s), owner.reshape(m, n_s), square_samples


def render_scene(camera, markers, dictionary_name, options=None, rng=None):
    """Render the camera image of square fiducial markers at given poses.

    Parameters
    ----------
    camera : CameraModel
        Intrinsics and distortion; the image has camera.width x camera.height pixels.
    markers : list of MarkerPlacement (or (id, T_cam_marker, size) tuples)
        Markers and their poses in the camera optical frame.
    dictionary_name : str
        OpenCV predefined dictionary, e.g. ``DICT_4X4_50``, ``DICT_APRILTAG_36h11``, ``DICT_ARUCO_ORIGINAL``.
    options : RenderOptions or None
        Scene, optics and sensor settings.
    rng : numpy.random.Generator or None
        Source of the sensor noise (the backdrop uses ``options.background_seed``).

    Returns
    -------
    RenderResult
        Image, gray, raw mosaic and the ground-truth corners / visibility.

    Notes
    -----
    The first render with a camera computes and caches the undistorted ray of every pixel (about 0.1-0.5 s
    for 640x480); later renders cost roughly (marker area in px) x samples_per_pixel plus (edge pixels) x
    edge_samples_per_pixel.
    """
    if not isinstance(camera, CameraModel):
        raise RendererError('camera must be a CameraModel, got %s' % type(camera).__name__)
    opts = options if options is not None else RenderOptions()
    if rng is None:
        rng = np.random.default_rng()
    _check_options(opts)
    placements = [m if isinstance(m, MarkerPlacement) else MarkerPlacement(*m) for m in markers]
    ids = [int(m.id) for m in placements]
    if len(set(ids)) != len(ids):
        raise RendererError('marker ids must be unique in one scene, got %s' % ids)
    radiance = _background(camera, opts)
    prepared = [_prepare(camera, m, dictionary_name, opts) for m in placements]
    visible_fraction = _draw_markers(radiance, camera.pixel_rays(), prepared, opts)
    true_corners, visible_ids = _ground_truth(camera, prepared, visible_fraction)
    image, bayer = _expose(radiance, camera, opts, rng)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return RenderResult(image_bgr=image, gray=gray, bayer=bayer, true_corners=true_corners,
                        visible_ids=visible_ids, visible_fraction=visible_fraction)


def _check_options(opts):
    if opts.bayer_pattern is not None and opts.bayer_pattern not in BAYER_PATTERNS:
        raise RendererError('unknown bayer_pattern %r (supported: %s)'
                            % (opts.bayer_pattern, ', '.join(BAYER_PATTERNS)))
    if int(opts.samples_per_pixel) < 1:
        raise RendererError('samples_per_pixel must be >= 1')
    if opts.gamma <= 0:
        raise RendererError('gamma must be positive')


def _prepare(camera, m, dictionary_name, opts):
    """Look up the print, extents and pixel box of one placement."""
    if not np.isfinite(m.size) or m.size <= 0:
        raise RendererError('marker %d: size must be a positive length in metres, got %r' % (m.id, m.size))
    R, t = _pose_matrix(m.T_cam_marker)
    bits = marker_cells(dictionary_name, m.id)
    half_sq = m.size / 2.0
    half_quiet = half_sq + opts.quiet_zone * m.size / bits.shape[0]
    half_extent = half_quiet + max(0.0, opts.mount_margin)
    roi = _marker_roi(camera, R, t, half_extent)
    return _Prepared(m, R, t, bits, half_sq, half_quiet, half_extent, roi)


def _draw_markers(radiance, rays, prepared, opts):
    """
    Composite the markers into ``radiance`` (h, w, 3) in place; return each marker's visible fraction.

    A first pass with few samples covers every pixel of the markers' boxes; pixels where those samples
    disagree (and their neighbours) are integrated again with many samples.
    """
    visible_fraction = {}
    rois = [p.roi for p in prepared if p.roi is not None]
    if not rois:
        return visible_fraction
    ux0, uy0 = min(r[0] for r in rois), min(r[1] for r in rois)
    ux1, uy1 = max(r[2] for r in rois), max(r[3] for r in rois)
    vv, uu = np.mgrid[uy0:uy1, ux0:ux1]
    us, vs = uu.ravel(), vv.ravel()
    # first pass: few samples everywhere; pixels whose samples agree are exact already
    value, owner, square_masks = _shade(rays, us, vs, _lattice_offsets(int(opts.samples_per_pixel)),
                                        prepared, opts)
    for k, samples in square_masks.items():
        won = int(np.count_nonzero(owner.ravel()[samples] == k))
        visible_fraction[prepared[k].marker.id] = won / samples.size if samples.size else 0.0
    mixed = _mixed_pixels(value, owner, uu.shape)
    hit = owner >= 0
    n_hit = hit.sum(axis=1).astype(np.float32) / owner.shape[1]
    sum_val = np.where(hit, value, 0.0).sum(axis=1, dtype=np.float32) / owner.shape[1]
    del value, owner, hit
    # second pass: edge pixels integrated with many samples, in chunks to bound memory
    edge_idx = np.nonzero(mixed)[0]
    edge_offsets = _lattice_offsets(int(max(opts.edge_samples_per_pixel, opts.samples_per_pixel)))
    chunk = max(1, EDGE_PASS_SAMPLES // edge_offsets.shape[0])
    for c0 in range(0, edge_idx.size, chunk):
        idx = edge_idx[c0:c0 + chunk]
        v2, o2, _ = _shade(rays, us[idx], vs[idx], edge_offsets, prepared, opts)
        hit2 = o2 >= 0
        n_hit[idx] = hit2.sum(axis=1).astype(np.float32) / o2.shape[1]
        sum_val[idx] = np.where(hit2, v2, 0.0).sum(axis=1, dtype=np.float32) / o2.shape[1]
    region = radiance[uy0:uy1, ux0:ux1]
    region[...] = (region * (1.0 - n_hit.reshape(uu.shape))[..., None]
                   + sum_val.reshape(uu.shape)[..., None])
    return visible_fraction


def _mixed_pixels(value, owner, shape):
    """
    Pixels (flat bool) of the first pass to integrate again.

    Those whose samples disagree, both pixels of any pure pair that differ (an edge can run through the
    gap between two pixels' outermost samples), plus their 4-neighbours.
    """
    mixed = (np.any(owner != owner[:, :1], axis=1) | np.any(value != value[:, :1], axis=1))
    mixed = mixed.reshape(shape)
    key = (value[:, 0] + 4.0 * owner[:, 0]).reshape(shape)
    step_x = key[:, 1:] != key[:, :-1]
    step_y = key[1:, :] != key[:-1, :]
    mixed[:, 1:] |= step_x
    mixed[:, :-1] |= step_x
    mixed[1:, :] |= step_y
    mixed[:-1, :] |= step_y
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
    return cv2.dilate(mixed.astype(np.uint8), cross).ravel() > 0


def _ground_truth(camera, prepared, visible_fraction):
    """Distorted corners (4, 2) px of every front-facing marker, and the ids fully visible."""
    h, w = camera.height, camera.width
    true_corners, visible_ids = {}, []
    for p in prepared:
        m, R, t = p.marker, p.R, p.t
        corners_cam = marker_object_points(m.size) @ R.T + t
        # front face towards the camera centre; an edge-on marker (|cos| < 1e-6) shows no code
        facing = -float(R[:, 2] @ t) > 1e-6 * float(np.linalg.norm(t))
        if not facing or np.any(corners_cam[:, 2] <= 0):
            continue
        px = camera.project(corners_cam)
        true_corners[m.id] = px
        inside = np.all((px[:, 0] >= -0.5) & (px[:, 0] <= w - 0.5)
                        & (px[:, 1] >= -0.5) & (px[:, 1] <= h - 0.5))
        if inside and visible_fraction.get(m.id, 0.0) >= MIN_VISIBLE_FRACTION:
            visible_ids.append(m.id)
    return true_corners, visible_ids


def _expose(radiance, camera, opts, rng):
    """Illumination, optics and sensor: (image (h, w, 3) uint8 as delivered, raw mosaic (h, w) or None)."""
    light = _illumination(camera, opts)
    if light is not None:
        radiance = radiance * light
    radiance = np.clip(radiance * np.float32(opts.exposure), 0.0, 1.0)
    radiance = _blur(radiance, opts)
    gain = np.asarray(opts.channel_gain, dtype=np.float32).reshape(-1)
    if gain.shape != (3,) or not np.all(np.isfinite(gain)) or np.any(gain < 0):
        raise RendererError('channel_gain must be three non-negative (B, G, R) factors, got %r'
                            % (opts.channel_gain,))
    if np.any(gain != 1.0):
        radiance = radiance * gain
    if opts.bayer_pattern is not None:
        signal = mosaic_bgr(radiance, opts.bayer_pattern)
    else:
        signal = radiance
    signal = _sensor_noise(signal, opts, rng)
    encoded = np.clip(signal, 0.0, 1.0) ** np.float32(1.0 / opts.gamma)
    quantised = np.clip(np.rint(encoded * 255.0), 0, 255).astype(np.uint8)
    if opts.bayer_pattern is not None:
        return demosaic(quantised, opts.bayer_pattern, opts.demosaic_method), quantised
    return quantised, None


def _sensor_noise(signal, opts, rng):
    out = signal.astype(np.float32)
    if opts.full_well_electrons:
        fw = float(opts.full_well_electrons)
        out = rng.poisson(np.clip(out, 0.0, None) * fw).astype(np.float32) / np.float32(fw)
    if opts.read_noise > 0:
        out = out + rng.standard_normal(out.shape, dtype=np.float32) * np.float32(opts.read_noise)
    return out


def render_markers(camera, markers, dictionary_name, options=None, rng=None):
    """Shorthand for :func:`render_scene` returning only the BGR image, (h, w, 3) uint8."""
    return render_scene(camera, markers, dictionary_name, options, rng).image_bgr
