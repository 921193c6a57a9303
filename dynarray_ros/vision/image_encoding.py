# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Raw image bytes (the data of a sensor_msgs/Image) to numpy arrays and back, including Bayer mosaics.

Supported ROS encodings: ``mono8``, ``mono16``, ``bgr8``, ``rgb8``, ``bgra8``, ``rgba8``, ``bayer_rggb8``,
``bayer_bggr8``, ``bayer_gbrg8``, ``bayer_grbg8``, and the 4:2:2 ``yuv422`` (= ``uyvy``) and ``yuv422_yuy2``
(= ``yuyv``), whose grey image is the luma Y as the camera sent it. A Bayer name gives the colours of the
top-left 2x2 block read row by row (``rggb``: R at (row 0, col 0), G at (0, 1) and (1, 0), B at (1, 1)).

OpenCV names its Bayer conversions after the second row's second and third pixels, so ROS ``rggb`` is
OpenCV ``BayerBG`` (OpenCV >= 5 also has the alias ``BayerRGGB`` with the same code).

A camera that gamma-encodes its raw mosaic (many USB and machine-vision cameras publishing ``bayer_*8``)
hands the demosaic non-linear values: interpolating them mixes light non-linearly, which moves the
edges of small black/white targets by an amount that depends on their size (measured on renders: the
edge fit's sides of a 0.12 m tag move outward by +0.050 px at 44 px and +0.028 px at 19 px; linearized
first, +0.004 and -0.012 px).  ``camera_gamma`` therefore linearizes the mosaic before demosaicing
(:func:`demosaic_linear`) and re-encodes the result.
"""

from dataclasses import dataclass
import functools
from typing import Optional
import warnings

import cv2
import numpy as np

# encoding -> (channels, bytes per channel)
ENCODINGS = {
    'mono8': (1, 1), 'mono16': (1, 2), 'bgr8': (3, 1), 'rgb8': (3, 1), 'bgra8': (4, 1), 'rgba8': (4, 1),
    'bayer_rggb8': (1, 1), 'bayer_bggr8': (1, 1), 'bayer_gbrg8': (1, 1), 'bayer_grbg8': (1, 1),
    'yuv422': (2, 1), 'uyvy': (2, 1), 'yuv422_yuy2': (2, 1), 'yuyv': (2, 1),
}
# 4:2:2 encoding -> (byte of Y within each 2-byte pixel, OpenCV decoding, OpenCV encoding); ROS's
# ``yuv422`` is the UYVY byte order and ``yuv422_yuy2`` the YUYV one (sensor_msgs image_encodings)
_YUV422 = {
    'yuv422': (1, cv2.COLOR_YUV2BGR_UYVY, cv2.COLOR_BGR2YUV_UYVY),
    'uyvy': (1, cv2.COLOR_YUV2BGR_UYVY, cv2.COLOR_BGR2YUV_UYVY),
    'yuv422_yuy2': (0, cv2.COLOR_YUV2BGR_YUYV, cv2.COLOR_BGR2YUV_YUYV),
    'yuyv': (0, cv2.COLOR_YUV2BGR_YUYV, cv2.COLOR_BGR2YUV_YUYV),
}
BAYER_PATTERNS = ('rggb', 'bggr', 'gbrg', 'grbg')
DEMOSAIC_METHODS = ('edge_aware', 'vng', 'bilinear')
# colour encoding -> OpenCV conversion into BGR and out of BGR (None: it is BGR)
_TO_BGR = {'bgr8': None, 'rgb8': cv2.COLOR_RGB2BGR, 'bgra8': cv2.COLOR_BGRA2BGR, 'rgba8': cv2.COLOR_RGBA2BGR}
_FROM_BGR = {'bgr8': None, 'rgb8': cv2.COLOR_BGR2RGB, 'bgra8': cv2.COLOR_BGR2BGRA,
             'rgba8': cv2.COLOR_BGR2RGBA}

# ROS pattern -> OpenCV two-letter name (present in OpenCV 3.x .. 5.x)
_CV_BAYER_NAME = {'rggb': 'BG', 'bggr': 'RG', 'gbrg': 'GR', 'grbg': 'GB'}
_CV_SUFFIX = {'edge_aware': '_EA', 'vng': '_VNG', 'bilinear': ''}
# BGR channel index at (row parity, col parity) for each pattern
_CHANNEL = {'r': 2, 'g': 1, 'b': 0}


class ImageEncodingError(ValueError):
    """Raised for image bytes that do not match their declared layout; the message says why."""


@dataclass
class DecodedImage:
    """A decoded image.

    Attributes
    ----------
    gray : ndarray of uint8, shape (height, width)
        Luminance (ITU-R BT.601 weights for colour sources; the Y samples of a 4:2:2 image).
    color_bgr : ndarray of uint8, shape (height, width, 3), or None
        Colour image in BGR order; None for mono encodings.
    mosaic : ndarray of uint8, shape (height, width), or None
        The raw Bayer samples of a ``bayer_*8`` image (one colour per pixel, as the camera encoded them),
        kept for sub-pixel fits that model the colour filter themselves
        (``FiducialDetector.detect(gray, mosaic, bayer_pattern)``); None for other encodings.
    bayer_pattern : str or None
        ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'`` with ``mosaic``, else None.
    """

    gray: np.ndarray
    color_bgr: Optional[np.ndarray]
    mosaic: Optional[np.ndarray] = None
    bayer_pattern: Optional[str] = None


def bayer_pattern(encoding):
    """Return the pattern (``'rggb'`` ...) of a ``bayer_*8`` encoding, or None for other encodings."""
    enc = encoding.strip().lower()
    if enc.startswith('bayer_') and enc.endswith('8') and enc[6:10] in BAYER_PATTERNS and len(enc) == 11:
        return enc[6:10]
    return None


def _check_gamma(gamma):
    gamma = float(gamma)
    if not (np.isfinite(gamma) and 0.2 <= gamma <= 5.0):
        raise ImageEncodingError('camera_gamma must be within 0.2..5 (1 = linear camera), got %r' % (gamma,))
    return gamma


@functools.lru_cache(maxsize=8)
def _linear_lut16(gamma):
    lut = np.rint((np.arange(256, dtype=np.float64) / 255.0) ** gamma * 65535.0).astype(np.uint16)
    lut.flags.writeable = False  # shared by every call with this gamma
    return lut


def bayer_channel_index(shape, pattern):
    """Return the colour filter site of every pixel of a Bayer mosaic.

    Parameters
    ----------
    shape : tuple of int
        ``(height, width)`` of the mosaic, px.
    pattern : str
        ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'``.

    Returns
    -------
    ndarray of int8, shape (height, width)
        0..3: the position of the pixel in the 2x2 block (row parity * 2 + column parity); the two green
        sites of a block get different indices (their gains differ slightly on real sensors).
    """
    if pattern not in _CV_BAYER_NAME:
        raise ImageEncodingError('unknown Bayer pattern %r (supported: %s)'
                                 % (pattern, ', '.join(BAYER_PATTERNS)))
    h, w = int(shape[0]), int(shape[1])
    rows = (np.arange(h) % 2)[:, None]
    cols = (np.arange(w) % 2)[None, :]
    return (2 * rows + cols).astype(np.int8)


def demosaic_linear(mosaic, pattern, gamma=1.0, method='edge_aware'):
    """Interpolate a linear-light colour image from a (possibly gamma-encoded) Bayer mosaic.

    The raw values are linearized (``linear = (value / 255) ** gamma``) into 16 bits before the
    interpolation, so the demosaic mixes light, not encoded values.

    Parameters
    ----------
    mosaic : ndarray of uint8, shape (height, width)
        Raw sensor values as the camera encoded them.
    pattern : str
        ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'``.
    gamma : float
        Encoding gamma of the camera (0.2..5; 1 for a linear camera).
    method : str
        ``'edge_aware'`` or ``'bilinear'``; ``'vng'`` (8-bit only in OpenCV) uses ``'edge_aware'``.

    Returns
    -------
    ndarray of float32, shape (height, width, 3)
        BGR linear light scaled to 0..255.
    """
    _check_bayer(pattern, method)
    raw = np.asarray(mosaic)
    if raw.ndim != 2 or raw.dtype != np.uint8:
        raise ImageEncodingError('a Bayer mosaic must be (h, w) uint8, got %s %s' % (raw.dtype, raw.shape))
    lin16 = cv2.LUT(raw, _linear_lut16(_check_gamma(gamma)))  # a uint8 lookup: 6x numpy's gather
    suffix = _CV_SUFFIX['edge_aware' if method == 'vng' else method]
    code = getattr(cv2, 'COLOR_Bayer%s2BGR%s' % (_CV_BAYER_NAME[pattern], suffix))
    out = cv2.cvtColor(np.ascontiguousarray(lin16), code).astype(np.float32)
    out *= np.float32(255.0 / 65535.0)
    return out


def _check_bayer(pattern, method):
    """Raise ``ImageEncodingError`` for an unknown Bayer pattern or demosaic method."""
    if pattern not in _CV_BAYER_NAME:
        raise ImageEncodingError('unknown Bayer pattern %r (supported: %s)'
                                 % (pattern, ', '.join(BAYER_PATTERNS)))
    if method not in _CV_SUFFIX:
        raise ImageEncodingError('unknown demosaic method %r (supported: %s)'
                                 % (method, ', '.join(DEMOSAIC_METHODS)))


def encode_gamma(linear, gamma):
    """Encode linear light (float, 0..255 scale, any shape) as uint8 ``255 (linear / 255) ** (1 / gamma)``."""
    lin = np.clip(np.asarray(linear, dtype=np.float32) / np.float32(255.0), 0.0, 1.0)
    if gamma != 1.0:
        lin = lin ** np.float32(1.0 / gamma)
    return np.clip(np.rint(lin * np.float32(255.0)), 0, 255).astype(np.uint8)


def demosaic(mosaic, pattern, method='vng', gamma=1.0):
    """Interpolate a full-colour image from a Bayer mosaic.

    Parameters
    ----------
    mosaic : ndarray of uint8, shape (height, width)
        Raw sensor values, one colour per pixel.
    pattern : str
        ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'`` (colours of the top-left 2x2 block, row by row).
    method : str
        ``'edge_aware'`` (OpenCV's edge-aware ``_EA`` demosaic: interpolates along, not across, edges),
        ``'vng'`` (variable number of gradients; the default, smallest error at edges; falls back to
        ``'edge_aware'`` on OpenCV versions with the misaligned VNG, see :func:`vng_is_reliable`) or
        ``'bilinear'`` (plain bilinear interpolation).
    gamma : float
        Encoding gamma of the raw values; other than 1, the mosaic is demosaiced in linear light
        (:func:`demosaic_linear`, ``'vng'`` then uses ``'edge_aware'``) and re-encoded with this gamma.

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        BGR image, encoded like the input.
    """
    if _check_gamma(gamma) != 1.0:
        return encode_gamma(demosaic_linear(mosaic, pattern, gamma, method), float(gamma))
    _check_bayer(pattern, method)
    if method == 'vng' and not vng_is_reliable():
        method = 'edge_aware'
    code = getattr(cv2, 'COLOR_Bayer%s2BGR%s' % (_CV_BAYER_NAME[pattern], _CV_SUFFIX[method]))
    return cv2.cvtColor(np.ascontiguousarray(mosaic, dtype=np.uint8), code)


@functools.lru_cache(maxsize=1)
def vng_is_reliable():
    """Check once whether this OpenCV's VNG demosaic is aligned with its input.

    OpenCV before 4.12 shifts the VNG output two rows down (opencv/opencv issues 5089 and 27225), which
    would move every detected corner. When the self-test fails, ``'vng'`` falls back to ``'edge_aware'``
    with a warning.
    """
    yy, xx = np.mgrid[0:48, 0:48]
    img = np.stack([80 + 60 * np.sin(xx / 5.0), 120 + 50 * np.cos(yy / 4.0),
                    100 + 40 * np.sin((xx + yy) / 6.0)], axis=-1).astype(np.uint8)
    out = cv2.cvtColor(mosaic_bgr(img, 'rggb'), getattr(cv2, 'COLOR_BayerBG2BGR_VNG'))
    err = np.abs(out[4:-4, 4:-4].astype(float) - img[4:-4, 4:-4]).mean()
    if err < 3.0:
        return True
    warnings.warn('OpenCV %s has the misaligned VNG demosaic (mean error %.1f gray levels on a test '
                  "pattern); using the edge-aware demosaic for 'vng'" % (cv2.__version__, err))
    return False


def mosaic_bgr(image_bgr, pattern):
    """Sample a BGR image through a Bayer colour filter array.

    Parameters
    ----------
    image_bgr : ndarray, shape (height, width, 3)
        Full-colour image (any dtype; the output keeps it).
    pattern : str
        ``'rggb'``, ``'bggr'``, ``'gbrg'`` or ``'grbg'``.

    Returns
    -------
    ndarray, shape (height, width)
        Each pixel holds the one channel its filter passes.
    """
    if pattern not in _CV_BAYER_NAME:
        raise ImageEncodingError('unknown Bayer pattern %r (supported: %s)'
                                 % (pattern, ', '.join(BAYER_PATTERNS)))
    img = np.asarray(image_bgr)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ImageEncodingError('a Bayer mosaic needs a (h, w, 3) BGR image, got shape %s' % (img.shape,))
    out = np.empty(img.shape[:2], dtype=img.dtype)
    for k, colour in enumerate(pattern):
        r, c = divmod(k, 2)
        out[r::2, c::2] = img[r::2, c::2, _CHANNEL[colour]]
    return out


def _as_bytes(data):
    if isinstance(data, (bytes, bytearray)):
        return bytes(data)
    if isinstance(data, np.ndarray):
        return data.astype(np.uint8, copy=False).tobytes()
    try:
        return memoryview(data).cast('B').tobytes()
    except TypeError:
        return bytes(bytearray(data))


def _mono16_to_8(img16, mono16_bits):
    if mono16_bits == 'auto':
        # the smallest bit depth holding the brightest pixel (a 12-bit sensor in mono16 stays 12-bit)
        peak = int(img16.max()) if img16.size else 0
        bits = max(8, min(16, int(peak).bit_length()))
    else:
        bits = int(mono16_bits)
        if not 8 <= bits <= 16:
            raise ImageEncodingError('mono16_bits must be 8..16 or "auto", got %r' % mono16_bits)
    scale = 255.0 / float((1 << bits) - 1)
    return np.clip(np.rint(img16.astype(np.float32) * scale), 0, 255).astype(np.uint8)


def decode_image(data, width, height, step, encoding, is_bigendian=False, demosaic_method='vng',
                 mono16_bits='auto', camera_gamma=1.0):
    """Decode the bytes of a sensor_msgs/Image.

    Parameters
    ----------
    data : bytes-like
        ``height`` rows of ``step`` bytes each (bytes beyond ``width * bytes_per_pixel`` are padding).
    width, height : int
        Image size in pixels.
    step : int
        Row length in bytes.
    encoding : str
        One of :data:`ENCODINGS` (ROS names, case-insensitive).
    is_bigendian : bool
        Byte order of ``mono16``.
    demosaic_method : str
        Bayer interpolation, see :func:`demosaic`. Default ``'vng'``: of OpenCV's methods it has the smallest
        error at black/white edges (measured ~5 gray levels RMS vs ~8 edge-aware, ~11 bilinear).
    mono16_bits : int or 'auto'
        Significant bits of ``mono16`` data mapped to 0..255; ``'auto'`` uses the smallest depth >= 8 bit
        that holds the brightest pixel (so 10/12-bit sensors are not rendered dark).
    camera_gamma : float
        Encoding gamma of a Bayer camera's raw values (0.2..5): other than 1, the mosaic is demosaiced in
        linear light and re-encoded (see :func:`demosaic`); the grey image is the luminance of linear
        light, re-encoded.  Ignored for other encodings.

    Returns
    -------
    DecodedImage
        ``gray`` (h, w) uint8, ``color_bgr`` (h, w, 3) uint8 or None, and for Bayer encodings the raw
        ``mosaic`` and its ``bayer_pattern``.

    Raises
    ------
    ImageEncodingError
        For an unknown encoding, a zero or negative size, ``step < width * bytes_per_pixel`` or fewer than
        ``step * height`` bytes.
    """
    enc = _check_encoding(encoding)
    rows, channels, depth = _image_rows(data, width, height, step, enc)
    height, width = rows.shape[0], rows.shape[1] // (channels * depth)
    if depth == 2:
        dtype = np.dtype('>u2' if is_bigendian else '<u2')
        img16 = np.ascontiguousarray(rows).view(dtype).reshape(height, width).astype(np.uint16)
        gray = _mono16_to_8(img16, mono16_bits)
        return DecodedImage(gray=gray, color_bgr=None)
    pix = np.ascontiguousarray(rows).reshape(height, width, channels) if channels > 1 else \
        np.ascontiguousarray(rows)
    if enc == 'mono8':
        return DecodedImage(gray=pix, color_bgr=None)
    pattern = bayer_pattern(enc)
    if pattern is not None:
        return _decode_bayer(pix, pattern, _check_gamma(camera_gamma), demosaic_method)
    if enc in _YUV422:
        return _decode_yuv422(pix, enc)
    code = _TO_BGR[enc]
    color = pix if code is None else cv2.cvtColor(pix, code)
    return DecodedImage(gray=cv2.cvtColor(color, cv2.COLOR_BGR2GRAY), color_bgr=color)


def _decode_yuv422(pix, enc):
    """Grey (the camera's luma Y, as sent) and colour images of 4:2:2 pixels (h, w, 2) uint8."""
    if pix.shape[1] % 2:
        raise ImageEncodingError('%s needs an even width (two pixels share U and V), got %d'
                                 % (enc, pix.shape[1]))
    luma, to_bgr, _ = _YUV422[enc]
    return DecodedImage(gray=np.ascontiguousarray(pix[:, :, luma]), color_bgr=cv2.cvtColor(pix, to_bgr))


def _check_encoding(encoding):
    """Return the lower-case name of a supported encoding, else raise ImageEncodingError."""
    enc = str(encoding).strip().lower()
    if enc not in ENCODINGS:
        raise ImageEncodingError('unknown image encoding %r (supported: %s)'
                                 % (encoding, ', '.join(ENCODINGS)))
    return enc


def _image_rows(data, width, height, step, enc):
    """Return the pixel bytes of an image message without row padding: (rows (h, w c d) uint8, c, d)."""
    try:
        width, height, step = int(width), int(height), int(step)
    except (TypeError, ValueError):
        raise ImageEncodingError('width, height and step must be integers')
    if width <= 0 or height <= 0:
        raise ImageEncodingError('image size must be positive, got %d x %d' % (width, height))
    channels, depth = ENCODINGS[enc]
    row_bytes = width * channels * depth
    if step < row_bytes:
        raise ImageEncodingError('step %d is smaller than width * bytes_per_pixel = %d * %d = %d for %s'
                                 % (step, width, channels * depth, row_bytes, enc))
    buf = _as_bytes(data)
    if len(buf) < step * height:
        raise ImageEncodingError('truncated image data: %d bytes, expected step * height = %d * %d = %d'
                                 % (len(buf), step, height, step * height))
    # a writable copy: callers draw on the result, and the message buffer must not change under them
    rows = np.frombuffer(buf, dtype=np.uint8, count=step * height).reshape(height, step)[:, :row_bytes].copy()
    return rows, channels, depth


def _decode_bayer(pix, pattern, gamma, demosaic_method):
    """Grey and colour images of a raw mosaic (h, w) uint8; demosaiced in linear light unless gamma is 1."""
    if gamma != 1.0:
        linear = demosaic_linear(pix, pattern, gamma, demosaic_method)
        gray = encode_gamma(cv2.cvtColor(linear, cv2.COLOR_BGR2GRAY), gamma)
        return DecodedImage(gray=gray, color_bgr=encode_gamma(linear, gamma), mosaic=pix,
                            bayer_pattern=pattern)
    color = demosaic(pix, pattern, demosaic_method)
    return DecodedImage(gray=cv2.cvtColor(color, cv2.COLOR_BGR2GRAY), color_bgr=color, mosaic=pix,
                        bayer_pattern=pattern)


def encode_image(image, encoding, is_bigendian=False, padding=0):
    """Encode an image as the bytes of a sensor_msgs/Image (for the simulator and tests).

    Parameters
    ----------
    image : ndarray, shape (h, w) gray or (h, w, 3) BGR
        uint8 (or uint16 for ``mono16``, which otherwise gets uint8 values times 257).
    encoding : str
        Target encoding, one of :data:`ENCODINGS`. A colour image for ``mono*`` is converted to luminance; a
        gray image for colour encodings is replicated; Bayer encodings sample the BGR image through the
        colour filter array (:func:`mosaic_bgr`); 4:2:2 encodings (``yuv422``/``uyvy``,
        ``yuv422_yuy2``/``yuyv``, even width) use OpenCV's BT.601 limited-range conversion.
    is_bigendian : bool
        Byte order for ``mono16``.
    padding : int
        Extra bytes at the end of every row (``step = width * bytes_per_pixel + padding``).

    Returns
    -------
    data : bytes
        ``height * step`` bytes.
    step : int
        Row length in bytes.
    """
    enc = _check_encoding(encoding)
    img = np.asarray(image)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3) or img.size == 0:
        raise ImageEncodingError('image must be (h, w) gray or (h, w, 3) BGR, got shape %s' % (img.shape,))
    channels, depth = ENCODINGS[enc]
    if enc == 'mono16':
        if img.ndim == 3:
            img = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_BGR2GRAY)
        px = img.astype(np.uint16) if img.dtype == np.uint16 else img.astype(np.uint16) * 257
        px = px.astype('>u2' if is_bigendian else '<u2').view(np.uint8).reshape(img.shape[0], -1)
    else:
        img = img.astype(np.uint8)
        if enc == 'mono8':
            px = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        else:
            bgr = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            pattern = bayer_pattern(enc)
            if pattern is not None:
                px = mosaic_bgr(bgr, pattern)
            elif enc in _YUV422:
                if bgr.shape[1] % 2:
                    raise ImageEncodingError('%s needs an even width, got %d' % (enc, bgr.shape[1]))
                px = cv2.cvtColor(bgr, _YUV422[enc][2])
            else:
                code = _FROM_BGR[enc]
                px = bgr if code is None else cv2.cvtColor(bgr, code)
        px = px.reshape(px.shape[0], -1)
    padding = int(padding)
    if padding < 0:
        raise ImageEncodingError('padding must be >= 0, got %d' % padding)
    step = px.shape[1] + padding
    if padding:
        px = np.hstack([px, np.zeros((px.shape[0], padding), dtype=np.uint8)])
    return np.ascontiguousarray(px).tobytes(), step


def linear_levels(gamma: float) -> np.ndarray:
    """Linear light x 255, shape (256,) float64, of each encoded grey level v: ``255 (v / 255)^gamma``."""
    if not gamma > 0:
        raise ImageEncodingError(f'gamma must be > 0, got {gamma}')
    x = np.arange(256, dtype=np.float64) / 255.0
    return 255.0 * x ** float(gamma)


def gamma_linearization_lut(gamma: float) -> np.ndarray:
    """
    Lookup table, shape (256,) uint8, mapping gamma-encoded grey levels to linear light (x 255).

    Edge-based corner refinement puts the edge where the intensity is half-way between black and white;
    on a gamma-encoded image (output = linear ** (1 / gamma)) that point lies on the dark side of the
    physical edge, by about 0.45 blur sigmas for gamma 2.2, so squares are measured too small and far
    markers too far (the paper's segmentation-threshold effect).  Apply the table before detection
    (``lut[gray]``); ``gamma = 1`` is the identity.
    """
    return np.clip(np.rint(linear_levels(gamma)), 0, 255).astype(np.uint8)


def linearize_gray(gray: np.ndarray, gamma: float) -> np.ndarray:
    """Undo the encoding gamma of a uint8 image of shape (h, w) (see :func:`gamma_linearization_lut`)."""
    gray = np.asarray(gray)
    if gray.dtype != np.uint8:
        raise ImageEncodingError(f'linearize_gray needs a uint8 image, got {gray.dtype}')
    if gamma == 1.0:
        return gray
    return gamma_linearization_lut(gamma)[gray]
