# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Pinhole camera intrinsics with lens distortion, as carried by a ROS CameraInfo message.

Three distortion models are supported, with the ROS names and OpenCV's coefficient order:

- ``plumb_bob``: (k1, k2, p1, p2, k3), OpenCV's radial-tangential model (4 or 5 coefficients).
- ``rational_polynomial``: (k1, k2, p1, p2, k3, k4, k5, k6), OpenCV's rational model (8 coefficients).
- ``equidistant``: (k1, k2, k3, k4), OpenCV's fisheye (Kannala-Brandt) model (4 coefficients).

An empty coefficient vector means no distortion (what a driver publishes for rectified images).
Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), x to the right, y down.
Normalized coordinates are (X / Z, Y / Z) of a point in the camera optical frame (z forward).
"""

import math

import cv2
import numpy as np
import yaml

DISTORTION_MODELS = ('plumb_bob', 'rational_polynomial', 'equidistant')
# coefficient counts accepted per model; 0 = no distortion
_ALLOWED_D_LENGTHS = {'plumb_bob': (0, 4, 5), 'rational_polynomial': (0, 8), 'equidistant': (0, 4)}
_FULL_D_LENGTH = {'plumb_bob': 5, 'rational_polynomial': 8, 'equidistant': 4}
# spellings other drivers use for the same models
_ZERO3 = np.zeros(3)  # the zero rotation / translation of a projection in the camera frame
_MODEL_ALIASES = {'fisheye': 'equidistant', 'kannala_brandt': 'equidistant', 'radtan': 'plumb_bob'}


class CameraModelError(ValueError):
    """Raised for camera parameters that cannot describe a real camera; the message names the problem."""


def _field(info, name, default=None):
    """Read ``name`` from a dict-like or an attribute-style (ROS message) CameraInfo."""
    if isinstance(info, dict):
        return info.get(name, default)
    return getattr(info, name, default)


class CameraModel:
    """Intrinsics K, distortion D and image size of one camera.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    K : array_like, shape (3, 3)
        Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels (no skew).
    D : array_like, shape (n,)
        Distortion coefficients in the order of ``distortion_model`` (see the module docstring).
    distortion_model : str
        One of ``plumb_bob``, ``rational_polynomial``, ``equidistant``.
    frame_id : str
        Optical frame of the camera (z forward, x right, y down).

    Raises
    ------
    CameraModelError
        Naming the problem: non-positive size, a K that is all zeros, has a non-positive focal length, skew
        or a wrong last row, non-finite values, an unknown model or a D of the wrong length.
    """

    def __init__(self, width, height, K, D=(), distortion_model='plumb_bob', frame_id=''):
        try:
            width_i, height_i = int(width), int(height)
        except (TypeError, ValueError):
            raise CameraModelError('image width/height must be integers, got %r x %r' % (width, height))
        if width_i <= 0 or height_i <= 0 or width_i != width or height_i != height:
            raise CameraModelError('image size must be positive integers, got %r x %r' % (width, height))
        K = np.asarray(K, dtype=float)
        if K.size == 9:
            K = K.reshape(3, 3)
        if K.shape != (3, 3):
            raise CameraModelError('camera matrix K must have 9 elements (3x3), got shape %s' % (K.shape,))
        if not np.all(np.isfinite(K)):
            raise CameraModelError('camera matrix K contains NaN or infinite values')
        if not np.any(K):
            raise CameraModelError('camera matrix K is all zeros: the camera is not calibrated')
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CameraModelError('focal lengths must be positive, got fx=%g fy=%g' % (K[0, 0], K[1, 1]))
        if abs(K[0, 1]) > 1e-9 * K[0, 0]:
            raise CameraModelError('camera matrix skew K[0,1]=%g is not supported (must be 0)' % K[0, 1])
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0:
            raise CameraModelError('camera matrix K must have the form [[fx,0,cx],[0,fy,cy],[0,0,1]], got %s'
                                   % K.tolist())
        model = str(distortion_model).strip().lower()
        model = _MODEL_ALIASES.get(model, model)
        D = np.asarray(D if D is not None else (), dtype=float).ravel()
        if model == '' or model == 'none':
            if np.any(D):
                raise CameraModelError('distortion coefficients %s given without a distortion_model'
                                       % D.tolist())
            model = 'plumb_bob'
        if model not in DISTORTION_MODELS:
            raise CameraModelError('unknown distortion_model %r (supported: %s)'
                                   % (distortion_model, ', '.join(DISTORTION_MODELS)))
        if D.size > _FULL_D_LENGTH[model] and not np.any(D[_FULL_D_LENGTH[model]:]):
            D = D[:_FULL_D_LENGTH[model]]  # OpenCV's 12/14-coefficient output with unused zero terms
        if D.size not in _ALLOWED_D_LENGTHS[model]:
            raise CameraModelError('distortion_model %r needs %s coefficients, got %d'
                                   % (model, ' or '.join(str(n) for n in _ALLOWED_D_LENGTHS[model] if n),
                                      D.size))
        if not np.all(np.isfinite(D)):
            raise CameraModelError('distortion coefficients contain NaN or infinite values')
        full = np.zeros(_FULL_D_LENGTH[model])
        full[:D.size] = D
        self.width = width_i
        self.height = height_i
        self.K = K.copy()
        self.D = full
        self.distortion_model = model
        self.frame_id = str(frame_id)
        self._grid_cache = None
        self._rectify_cache = None

    # ------------------------------------------------------------------ properties
    @property
    def fx(self):
        """Horizontal focal length (px)."""
        return float(self.K[0, 0])

    @property
    def fy(self):
        """Vertical focal length (px)."""
        return float(self.K[1, 1])

    @property
    def cx(self):
        """Principal point x (px)."""
        return float(self.K[0, 2])

    @property
    def cy(self):
        """Principal point y (px)."""
        return float(self.K[1, 2])

    @property
    def is_distorted(self):
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.D))

    def __repr__(self):
        return ('CameraModel(%dx%d, fx=%.2f, fy=%.2f, cx=%.2f, cy=%.2f, %s D=%s)'
                % (self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.distortion_model,
                   np.round(self.D, 6).tolist()))

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def from_fov(cls, width=640, height=480, hfov_deg=60.0, D=(), distortion_model='plumb_bob',
                 frame_id='camera_optical'):
        """Build a camera with square pixels and the principal point at the image centre.

        Parameters
        ----------
        width, height : int
            Image size (px).
        hfov_deg : float
            Horizontal field of view of the ideal pinhole (degrees), 0 < hfov < 180.
        D, distortion_model
            Optional distortion (see the class docstring).

        Returns
        -------
        CameraModel
            E.g. 640x480 at 60 degrees gives fx = fy = 554.26 px, cx = 319.5, cy = 239.5.
        """
        if not 0.0 < hfov_deg < 180.0:
            raise CameraModelError('horizontal field of view must be in (0, 180) degrees, got %g' % hfov_deg)
        f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)
        K = [[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
        return cls(width, height, K, D, distortion_model, frame_id)

    @classmethod
    def from_camera_info(cls, info):
        """Build from a CameraInfo given as a dict or a ROS message-like object.

        Reads ``width``, ``height``, ``k`` (9,), ``d`` (n,), ``distortion_model`` and ``frame_id`` (or
        ``header.frame_id``). Upper-case ``K``/``D`` keys (ROS 1 style) are accepted too.
        """
        if info is None:
            raise CameraModelError('no camera_info given')
        k = _field(info, 'k', None)
        if k is None:
            k = _field(info, 'K', None)
        d = _field(info, 'd', None)
        if d is None:
            d = _field(info, 'D', ())
        if k is None:
            raise CameraModelError('camera_info has no camera matrix k')
        width = _field(info, 'width', None)
        height = _field(info, 'height', None)
        if width is None or height is None:
            raise CameraModelError('camera_info has no width/height')
        frame_id = _field(info, 'frame_id', None)
        if frame_id is None:
            header = _field(info, 'header', None)
            frame_id = _field(header, 'frame_id', '') if header is not None else ''
        return cls(width, height, np.asarray(k, dtype=float), np.asarray(d, dtype=float),
                   _field(info, 'distortion_model', 'plumb_bob') or '', frame_id)

    from_camera_info_dict = from_camera_info

    def to_camera_info_dict(self):
        """Return the CameraInfo fields as a dict (width, height, k, d, r, p, distortion_model, frame_id).

        ``r`` is the identity and ``p`` = [K | 0] (a monocular camera rectified to itself).
        """
        P = np.hstack([self.K, np.zeros((3, 1))])
        return {'width': self.width, 'height': self.height, 'k': self.K.ravel().tolist(),
                'd': self.D.tolist(), 'r': np.eye(3).ravel().tolist(), 'p': P.ravel().tolist(),
                'distortion_model': self.distortion_model, 'frame_id': self.frame_id}

    def to_camera_info_yaml(self, camera_name='camera'):
        """Serialise in the ROS camera_calibration YAML format (what camera drivers load).

        Returns
        -------
        str
            YAML with image_width, image_height, camera_name, camera_matrix, distortion_model,
            distortion_coefficients, rectification_matrix, projection_matrix.
        """
        info = self.to_camera_info_dict()

        def mat(rows, cols, data):
            return {'rows': rows, 'cols': cols, 'data': [float(v) for v in data]}

        doc = {'image_width': self.width, 'image_height': self.height, 'camera_name': str(camera_name),
               'camera_matrix': mat(3, 3, info['k']), 'distortion_model': self.distortion_model,
               'distortion_coefficients': mat(1, len(info['d']), info['d']),
               'rectification_matrix': mat(3, 3, info['r']), 'projection_matrix': mat(3, 4, info['p'])}
        return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)

    @classmethod
    def from_camera_info_yaml(cls, text, frame_id=''):
        """Parse the ROS camera_calibration YAML format (see :meth:`to_camera_info_yaml`).

        Raises
        ------
        CameraModelError
            Naming the missing or malformed key.
        """
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise CameraModelError('camera_info YAML does not parse: %s' % exc)
        if not isinstance(doc, dict):
            raise CameraModelError('camera_info YAML must be a mapping')

        def matrix(key, rows, cols=None, required=True):
            entry = doc.get(key)
            if entry is None:
                if required:
                    raise CameraModelError('camera_info YAML is missing %r' % key)
                return None
            if not isinstance(entry, dict) or 'data' not in entry:
                raise CameraModelError('camera_info YAML key %r must be a mapping with rows, cols, data'
                                       % key)
            data = np.asarray(entry['data'], dtype=float).ravel()
            r = int(entry.get('rows', rows))
            c = int(entry.get('cols', data.size // max(r, 1) if cols is None else cols))
            if data.size != r * c:
                raise CameraModelError('camera_info YAML key %r: %d values for %dx%d'
                                       % (key, data.size, r, c))
            return data

        for key in ('image_width', 'image_height'):
            if key not in doc:
                raise CameraModelError('camera_info YAML is missing %r' % key)
        K = matrix('camera_matrix', 3, 3)
        if K.size != 9:
            raise CameraModelError('camera_info YAML key camera_matrix must be 3x3')
        D = matrix('distortion_coefficients', 1, required=False)
        return cls(doc['image_width'], doc['image_height'], K, D if D is not None else (),
                   doc.get('distortion_model', 'plumb_bob') or '', frame_id)

    # ------------------------------------------------------------------ distortion on normalized coordinates
    def distort_normalized(self, xy):
        """Apply the lens distortion to ideal normalized coordinates.

        Parameters
        ----------
        xy : array_like, shape (..., 2)
            Ideal (undistorted) normalized coordinates X/Z, Y/Z.

        Returns
        -------
        ndarray, shape (..., 2)
            Distorted normalized coordinates; pixel = K @ [xd, yd, 1].
        """
        xy = np.asarray(xy, dtype=float)
        x, y = xy[..., 0], xy[..., 1]
        d = self.D
        if self.distortion_model == 'equidistant':
            r = np.hypot(x, y)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1.0 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
            with np.errstate(invalid='ignore', divide='ignore'):
                scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
            return np.stack([x * scale, y * scale], axis=-1)
        r2 = x * x + y * y
        k1, k2, p1, p2, k3 = d[:5]
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if self.distortion_model == 'rational_polynomial':
            k4, k5, k6 = d[5:8]
            radial = radial / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def _distortion_jacobian(self, xy, h=1e-7):
        """d(distorted normalized)/d(ideal normalized), shape (..., 2, 2), by central differences."""
        jac = np.empty(xy.shape[:-1] + (2, 2))
        for k in range(2):
            step = np.zeros(2)
            step[k] = h
            diff = self.distort_normalized(xy + step) - self.distort_normalized(xy - step)
            jac[..., :, k] = diff / (2 * h)
        return jac

    def _pixels_to_distorted_normalized(self, px):
        px = np.asarray(px, dtype=float)
        return np.stack([(px[..., 0] - self.cx) / self.fx, (px[..., 1] - self.cy) / self.fy], axis=-1)

    def _undistort_normalized(self, xd, tol_px=1e-7, max_iter=20):
        """Invert :meth:`distort_normalized` by Newton's method; returns (xy, converged)."""
        shape = xd.shape
        xd = xd.reshape(-1, 2)
        # initial guess from OpenCV's fixed-point undistortion, then Newton on our exact model
        pts = xd.reshape(-1, 1, 2).astype(np.float64)
        eye = np.eye(3)
        if not self.is_distorted:
            return xd.reshape(shape).copy(), np.ones(shape[:-1], dtype=bool)
        if self.distortion_model == 'equidistant':
            xy = cv2.fisheye.undistortPoints(pts, eye, self.D.reshape(4, 1)).reshape(-1, 2)
        else:
            xy = cv2.undistortPoints(pts, eye, self.D).reshape(-1, 2)
        xy = np.where(np.isfinite(xy), xy, xd)
        tol = tol_px / max(self.fx, self.fy)
        for _ in range(max_iter):
            res = self.distort_normalized(xy) - xd
            err = np.max(np.abs(res), axis=-1)
            active = err > tol
            if not np.any(active):
                break
            jac = self._distortion_jacobian(xy[active])
            det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
            det = np.where(np.abs(det) > 1e-12, det, np.nan)
            r = res[active]
            dx = (jac[:, 1, 1] * r[:, 0] - jac[:, 0, 1] * r[:, 1]) / det
            dy = (-jac[:, 1, 0] * r[:, 0] + jac[:, 0, 0] * r[:, 1]) / det
            xy[active] -= np.stack([dx, dy], axis=-1)
        res = self.distort_normalized(xy) - xd
        converged = np.all(np.isfinite(xy), axis=-1) & (np.max(np.abs(res), axis=-1) <= 100 * tol)
        jac = self._distortion_jacobian(xy)
        det = jac[:, 0, 0] * jac[:, 1, 1] - jac[:, 0, 1] * jac[:, 1, 0]
        # beyond the fold of a strong radial model the mapping is not invertible: the solution must lie on
        # the rising branch (the image moves outward with the ray) and on the same side of the axis
        r = np.hypot(xy[:, :1], xy[:, 1:])
        r_hat = xy / np.maximum(r, 1e-12)
        radial_slope = np.einsum('ni,nij,nj->n', r_hat, jac, r_hat)
        on_axis = r[:, 0] < 1e-9
        converged &= (det > 0) & ((radial_slope > 0) | on_axis) & (np.einsum('ni,ni->n', xy, xd) >= 0)
        if self.distortion_model == 'equidistant':
            converged &= np.hypot(xy[:, 0], xy[:, 1]) < 1e6
        return xy.reshape(shape), converged.reshape(shape[:-1])

    # ------------------------------------------------------------------ public projection API
    def project(self, points_cam):
        """Project 3D points in the camera optical frame to distorted pixel coordinates.

        Parameters
        ----------
        points_cam : array_like, shape (n, 3)
            Points in metres, optical frame (z forward).

        Returns
        -------
        ndarray, shape (n, 2)
            Pixel coordinates (OpenCV convention); NaN for points with z <= 0 (behind the camera).
        """
        pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        front = pts[:, 2] > 1e-12
        if front.all():  # the usual case (the pose solver projects thousands of times per image)
            return self._project_front(np.ascontiguousarray(pts))
        out = np.full((pts.shape[0], 2), np.nan)
        if front.any():
            out[front] = self._project_front(np.ascontiguousarray(pts[front]))
        return out

    def _project_front(self, p):
        """Project contiguous points (n, 3) m with z > 0 to pixels (n, 2)."""
        if self.distortion_model == 'equidistant':
            proj, _ = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), _ZERO3, _ZERO3, self.K,
                                                self.D.reshape(4, 1))
        else:
            proj, _ = cv2.projectPoints(p, _ZERO3, _ZERO3, self.K, self.D)
        return proj.reshape(-1, 2)

    def undistort_points(self, px):
        """Map distorted pixel coordinates to ideal normalized coordinates X/Z, Y/Z.

        Parameters
        ----------
        px : array_like, shape (n, 2)
            Pixel coordinates in the (distorted) image.

        Returns
        -------
        ndarray, shape (n, 2)
            Normalized coordinates, exact to < 1e-7 px when re-projected; NaN where the distortion cannot be
            inverted (outside the valid region of a strong radial model).
        """
        px = np.asarray(px, dtype=float).reshape(-1, 2)
        xy, ok = self._undistort_normalized(self._pixels_to_distorted_normalized(px))
        xy[~ok] = np.nan
        return xy

    def undistort_pixels(self, px):
        """Map distorted pixel coordinates to the pixels of the ideal pinhole camera with the same K.

        Parameters
        ----------
        px : array_like, shape (n, 2)

        Returns
        -------
        ndarray, shape (n, 2)
            K @ [x, y, 1] of :meth:`undistort_points` (NaN where not invertible).
        """
        xy = self.undistort_points(px)
        return np.stack([xy[:, 0] * self.fx + self.cx, xy[:, 1] * self.fy + self.cy], axis=-1)

    def pixel_rays(self):
        """Undistorted normalized coordinates of every pixel centre, cached (used by the renderer).

        Returns
        -------
        xy : ndarray, shape (height, width, 2)
            Normalized coordinates of each pixel centre (pixel (row v, col u) at image point (u, v)).
        jac : ndarray, shape (height, width, 2, 2)
            d(normalized)/d(pixel) at each centre, to map sub-pixel offsets.
        valid : ndarray of bool, shape (height, width)
            False where the distortion could not be inverted.
        """
        if self._grid_cache is None:
            u, v = np.meshgrid(np.arange(self.width, dtype=float), np.arange(self.height, dtype=float))
            px = np.stack([u, v], axis=-1)
            xy, ok = self._undistort_normalized(self._pixels_to_distorted_normalized(px))
            xy_flat = np.where(ok.reshape(-1, 1), xy.reshape(-1, 2), 0.0)
            jd = self._distortion_jacobian(xy_flat)  # d(distorted)/d(ideal)
            det = jd[:, 0, 0] * jd[:, 1, 1] - jd[:, 0, 1] * jd[:, 1, 0]
            det = np.where(np.abs(det) > 1e-12, det, 1.0)
            inv = np.empty_like(jd)
            inv[:, 0, 0] = jd[:, 1, 1] / det
            inv[:, 1, 1] = jd[:, 0, 0] / det
            inv[:, 0, 1] = -jd[:, 0, 1] / det
            inv[:, 1, 0] = -jd[:, 1, 0] / det
            # chain rule through the pixel -> distorted-normalized scaling
            inv[:, :, 0] /= self.fx
            inv[:, :, 1] /= self.fy
            self._grid_cache = (xy.reshape(self.height, self.width, 2),
                                inv.reshape(self.height, self.width, 2, 2), ok)
        return self._grid_cache

    def rectify(self, image, interpolation=cv2.INTER_LINEAR):
        """Remove the lens distortion from an image (same K, distortion-free output).

        Parameters
        ----------
        image : ndarray, shape (height, width) or (height, width, c)

        Returns
        -------
        ndarray
            The image of the ideal pinhole camera with matrix K; pixels with no source are 0.
        """
        if image.shape[0] != self.height or image.shape[1] != self.width:
            raise CameraModelError('image is %dx%d but the camera is %dx%d'
                                   % (image.shape[1], image.shape[0], self.width, self.height))
        if not self.is_distorted:
            return image.copy()
        if self._rectify_cache is None:
            size = (self.width, self.height)
            if self.distortion_model == 'equidistant':
                m1, m2 = cv2.fisheye.initUndistortRectifyMap(self.K, self.D.reshape(4, 1), np.eye(3), self.K,
                                                             size, cv2.CV_32FC1)
            else:
                m1, m2 = cv2.initUndistortRectifyMap(self.K, self.D, np.eye(3), self.K, size, cv2.CV_32FC1)
            self._rectify_cache = (m1, m2)
        m1, m2 = self._rectify_cache
        return cv2.remap(image, m1, m2, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
