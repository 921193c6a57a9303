# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Rigid transforms, unit quaternions (x, y, z, w), pose interpolation and the speed of sound.

Conventions: a ``Transform`` named ``T_a_b`` maps points expressed in frame ``b`` into frame ``a``
(``p_a = R @ p_b + t``), so ``T_a_c = T_a_b.compose(T_b_c)``.  Quaternions are ROS-ordered
``(x, y, z, w)`` and returned with ``w >= 0``.  Distances in metres, times in seconds.
"""

from bisect import bisect_left
from dataclasses import dataclass
import math
from typing import Optional

import numpy as np

from dynarray_ros.core.timeline import DEFAULT_CONFIRM, REANCHOR, Timeline

# A quaternion whose norm is within this of 1 is renormalised silently (float32 round trips,
# ROS message rounding); anything further away is a caller bug and is rejected.
QUATERNION_NORM_TOLERANCE = 1e-2
#: s of stamps a pose may lie ahead of the newest one before it is a clock jump held for confirmation:
#: odometry comes at 1 Hz or faster, so a longer gap of stamps is a jump until later poses agree
POSE_TIME_JUMP_S = 5.0


def normalize_quaternion(q, tolerance=QUATERNION_NORM_TOLERANCE):
    """
    Return the unit quaternion of ``q`` (x, y, z, w), shape (4,).

    Raises ``ValueError`` when ``q`` is not finite, has the wrong shape or its norm differs from 1 by
    more than ``tolerance``.
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        raise ValueError(f'quaternion must have shape (4,) as (x, y, z, w), got {q.shape}')
    # scalar math: this runs for every odometry message, where numpy's per-call cost dominates
    x, y, z, w = q.tolist()
    if not all(map(math.isfinite, (x, y, z, w))):
        raise ValueError(f'quaternion is not finite: {q.tolist()}')
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if abs(norm - 1.0) > tolerance:
        raise ValueError(f'quaternion {q.tolist()} is not a unit quaternion (norm {norm:.6g}, '
                         f'tolerance {tolerance:g})')
    return q / norm


def quaternion_to_matrix(q):
    """
    Rotation matrix (3, 3) of a unit quaternion ``q`` = (x, y, z, w), shape (4,).

    Nearly-unit quaternions are renormalised; see ``normalize_quaternion`` for the errors.
    """
    return _unit_quaternion_matrix(normalize_quaternion(q))


def _unit_quaternion_matrix(q):
    """Rotation matrix (3, 3) of a unit-norm quaternion (4,): a proper rotation by construction."""
    x, y, z, w = q.tolist()
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _check_rotation(R, tolerance=1e-6):
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f'rotation must have shape (3, 3), got {R.shape}')
    if not np.all(np.isfinite(R)):
        raise ValueError('rotation matrix is not finite')
    err = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if err > tolerance or np.linalg.det(R) < 0:
        raise ValueError(f'matrix is not a proper rotation (|R R^T - I|max = {err:.3g}, '
                         f'det = {np.linalg.det(R):.6g})')
    return R


def matrix_to_quaternion(R):
    """
    Return the unit quaternion (x, y, z, w), shape (4,), ``w >= 0``, of a rotation matrix ``R`` (3, 3).

    Uses the numerically stable largest-diagonal branch (Shepperd).  Raises ``ValueError`` when
    ``R`` is not orthonormal with determinant +1 (tolerance 1e-6).
    """
    return _rotation_quaternion(_check_rotation(R))


def _rotation_quaternion(R):
    """Return the unit quaternion (4,), ``w >= 0``, of a proper rotation matrix ``R`` (3, 3), checked."""
    tr = np.trace(R)
    diag = np.diag(R)
    if tr >= diag.max():
        w = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
        s = 0.25 / w
        q = [(R[2, 1] - R[1, 2]) * s, (R[0, 2] - R[2, 0]) * s, (R[1, 0] - R[0, 1]) * s, w]
    else:
        i = int(np.argmax(diag))
        j, k = (i + 1) % 3, (i + 2) % 3
        v = 0.5 * math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 0.0))
        s = 0.25 / v
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) * s]
        q[i] = v
        q[j] = (R[j, i] + R[i, j]) * s
        q[k] = (R[k, i] + R[i, k]) * s
    q = np.asarray(q)
    if q[3] < 0:
        q = -q
    return q / np.linalg.norm(q)


def slerp(q0, q1, fraction):
    """
    Spherical linear interpolation between unit quaternions (4,) at ``fraction`` in [0, 1].

    Takes the short way round (q and -q are the same rotation).  Returns a unit quaternion (4,).
    """
    q0 = normalize_quaternion(q0)
    q1 = normalize_quaternion(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        # nearly parallel: linear interpolation is exact to first order and avoids 0/0
        q = q0 + fraction * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(dot, 1.0))
    s = math.sin(theta)
    return (math.sin((1.0 - fraction) * theta) * q0 + math.sin(fraction * theta) * q1) / s


@dataclass(frozen=True, eq=False)
class Transform:
    """
    Rigid transform ``p_a = rotation @ p_b + translation``.

    Attributes
    ----------
    rotation : ndarray (3, 3)
        Proper rotation matrix.
    translation : ndarray (3,)
        Translation in metres.

    """

    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self):
        self._freeze(_check_rotation(self.rotation), self.translation)

    def _freeze(self, R, translation):
        t = np.asarray(translation, dtype=float)
        if t.shape != (3,):
            raise ValueError(f'translation must have shape (3,), got {t.shape}')
        if not np.all(np.isfinite(t)):
            raise ValueError(f'translation is not finite: {t.tolist()}')
        R = R.copy()
        t = t.copy()
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, 'rotation', R)
        object.__setattr__(self, 'translation', t)

    @classmethod
    def identity(cls):
        """Return the identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_pose(cls, position, quaternion):
        """Transform from a position (3,) in metres and an orientation quaternion (x, y, z, w) (4,)."""
        q = normalize_quaternion(quaternion)
        # a unit quaternion's matrix is a proper rotation: no orthonormality check (odometry rate path)
        transform = cls.__new__(cls)
        transform._freeze(_unit_quaternion_matrix(q), position)
        if q[3] < 0:
            q = -q
        q.setflags(write=False)
        object.__setattr__(transform, '_quaternion', q)
        return transform

    @property
    def quaternion(self):
        """Return the orientation as a unit quaternion, shape (4,) ordered x, y, z, w, read-only."""
        q = getattr(self, '_quaternion', None)
        if q is None:
            q = _rotation_quaternion(self.rotation)     # checked when the transform was made
            q.setflags(write=False)
            object.__setattr__(self, '_quaternion', q)
        return q

    def as_matrix(self):
        """Homogeneous 4x4 matrix, shape (4, 4)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    def apply(self, points):
        """Map points (n, 3) or a single point (3,) in metres; returns the same shape."""
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (3,) or p.ndim > 2:
            raise ValueError(f'points must have shape (3,) or (n, 3), got {p.shape}')
        return p @ self.rotation.T + self.translation

    def compose(self, other):
        """Return ``self * other`` (``other`` first, then ``self``), so ``T_a_c = T_a_b * T_b_c``."""
        return Transform(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def inverse(self):
        """Return the inverse transform (``T_b_a`` of ``T_a_b``)."""
        Rt = self.rotation.T
        return Transform(Rt, -Rt @ self.translation)

    def __repr__(self):
        q = np.round(self.quaternion, 6).tolist()
        return f'Transform(translation={np.round(self.translation, 6).tolist()}, quaternion_xyzw={q})'


class PoseBuffer:
    """
    Time-stamped poses (e.g. world <- base) with interpolation at arbitrary stamps.

    Parameters
    ----------
    max_poses : int
        The oldest poses are dropped beyond this many.
    max_span_s : float
        Poses older than the newest stamp minus this (s) are dropped.
    tolerance_s : float
        A query up to this many seconds outside the buffered span returns the nearest end pose
        (held, not extrapolated); further outside returns ``None``.
    max_speed : float or None
        m/s. A pose farther from its predecessor (in stamp order) than ``max_speed * dt +
        position_slack`` is an implausible jump: it is refused and counted (``n_jumps``). None: no check.
    max_angular_speed : float or None
        rad/s, the same for the rotation angle between the two orientations (``angle_slack`` rad slack).
    position_slack, angle_slack : float
        m and rad allowed on top of the speed limits (odometry noise over very short ``dt``).
    jump_persist : int
        A jump that persists is a re-localisation, not a glitch: when this many consecutive refused
        poses are consistent with each other (within the same limits), they are accepted, counted in
        ``n_relocalizations``, and the buffer is not interpolated across the jump (a query between the
        last pose before it and the first after it is answered like one outside the span).
    max_time_jump_s : float
        A stamp more than this ahead of the newest pose, or older than the span kept (``max_span_s``
        behind the newest), is a jump of the clock (`core.timeline`): the pose is held and refused
        (``n_time_jumps``) unless ``time_confirm`` consecutive consistent poses confirm the new timeline;
        then the buffer re-anchors on them (``n_reanchors``): a timeline behind the old one replaces it
        (replay loop, restarted simulator), one ahead continues it without interpolation across the gap.
        Recovery: the ``time_confirm``-th pose of the new timeline is used.
    time_confirm : int
        Consecutive consistent poses that confirm a new timeline.

    Attributes
    ----------
    n_jumps : int
        Poses refused as implausible jumps (including those later accepted as a re-localisation).
    n_relocalizations : int
        Jumps accepted because they persisted.
    last_rejection : str
        Why the latest pose was refused ('' if none yet).
    n_time_jumps, n_reanchors : int
        Poses refused for their stamp; re-anchors on a confirmed new timeline.

    """

    def __init__(self, max_poses=2000, max_span_s=30.0, tolerance_s=0.02, max_speed=5.0,
                 max_angular_speed=10.0, position_slack=0.1, angle_slack=0.2, jump_persist=3,
                 max_time_jump_s=POSE_TIME_JUMP_S, time_confirm=DEFAULT_CONFIRM):
        if max_poses < 1:
            raise ValueError(f'max_poses must be >= 1, got {max_poses}')
        if not max_span_s > 0:
            raise ValueError(f'max_span_s must be > 0, got {max_span_s}')
        if not tolerance_s >= 0:
            raise ValueError(f'tolerance_s must be >= 0, got {tolerance_s}')
        self.max_poses = int(max_poses)
        self.max_span_s = float(max_span_s)
        self.tolerance_s = float(tolerance_s)
        for name, value in (('max_speed', max_speed), ('max_angular_speed', max_angular_speed)):
            if value is not None and not value > 0:
                raise ValueError(f'{name} must be > 0 or None, got {value}')
        if not (position_slack >= 0 and angle_slack >= 0):
            raise ValueError('position_slack and angle_slack must be >= 0')
        if int(jump_persist) < 1:
            raise ValueError(f'jump_persist must be >= 1, got {jump_persist}')
        self.max_speed = None if max_speed is None else float(max_speed)
        self.max_angular_speed = None if max_angular_speed is None else float(max_angular_speed)
        self.position_slack = float(position_slack)
        self.angle_slack = float(angle_slack)
        self.jump_persist = int(jump_persist)
        self.n_jumps = 0
        self.n_relocalizations = 0
        self.last_rejection = ''
        self.timeline = Timeline('odometry', max_time_jump_s, self.max_span_s, time_confirm)
        self._time_held = []  # poses refused for their stamp that may start a new timeline
        self._stamps = []
        self._positions = []
        self._quaternions = []
        self._breaks = set()  # stamps that start a new segment (after a re-localisation)
        self._pending = []    # refused poses that may turn out to be a re-localisation

    def __len__(self):
        return len(self._stamps)

    @property
    def span(self):
        """(oldest, newest) buffered stamps in seconds, or ``None`` when empty."""
        if not self._stamps:
            return None
        return self._stamps[0], self._stamps[-1]

    def clear(self):
        """Forget all poses."""
        self._stamps.clear()
        self._positions.clear()
        self._quaternions.clear()
        self._breaks.clear()
        self._pending.clear()
        self._time_held.clear()
        self.timeline.reset()

    @property
    def n_time_jumps(self) -> int:
        """Poses refused because their stamp jumped ahead or behind (`max_time_jump_s`)."""
        return self.timeline.counts['ahead'] + self.timeline.counts['behind']

    @property
    def n_reanchors(self) -> int:
        """Times the buffer re-anchored on a confirmed new timeline."""
        return self.timeline.counts[REANCHOR]

    def add(self, stamp, transform):
        """
        Insert ``transform`` (a ``Transform``) at ``stamp`` (s); a pose at an equal stamp is replaced.

        Out-of-order stamps are inserted in order.  Raises ``ValueError`` for a non-finite stamp.
        Returns ``'ok'``, ``'jump'`` (refused as an implausible jump, see ``last_rejection``),
        ``'relocalized'`` (a persisting jump accepted), ``'time_jump'`` (refused for its stamp) or
        ``'reanchored'`` (a confirmed new timeline taken).
        """
        if not isinstance(transform, Transform):
            raise TypeError(f'transform must be a Transform, got {type(transform).__name__}')
        return self._insert(stamp, transform.translation, transform.quaternion)

    def add_pose(self, stamp, position, quaternion):
        """
        Insert a pose given as position (3,) m and quaternion (x, y, z, w) (4,) at ``stamp`` (s).

        Nearly-unit quaternions are renormalised; NaN or clearly non-unit ones raise ``ValueError``.
        Returns the same status as ``add``.
        """
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f'position must be a finite (3,) vector, got {p!r}')
        return self._insert(stamp, p, normalize_quaternion(quaternion))

    def _jump(self, t0, p0, q0, t1, p1, q1):
        """Describe why pose 1 cannot follow pose 0 (stamps s, positions m, quaternions), or ''."""
        dt = abs(t1 - t0)
        if self.max_speed is not None:
            dist = float(np.linalg.norm(np.asarray(p1) - np.asarray(p0)))
            if dist > self.max_speed * dt + self.position_slack:
                return (f'odometry jump: {dist:.3g} m in {dt:.3g} s (limit {self.max_speed:g} m/s + '
                        f'{self.position_slack:g} m)')
        if self.max_angular_speed is not None:
            angle = 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))
            if angle > self.max_angular_speed * dt + self.angle_slack:
                return (f'odometry jump: {angle:.3g} rad in {dt:.3g} s (limit {self.max_angular_speed:g} '
                        f'rad/s + {self.angle_slack:g} rad)')
        return ''

    def _check_time(self, stamp, position, quaternion):
        """Judge the stamp on the timeline: None to go on, else the outcome (pose held or re-anchored)."""
        verdict = self.timeline.judge(stamp)
        if verdict.kind == 'ok':
            self._time_held.clear()
            return None
        self._time_held.append((stamp, np.array(position, dtype=float), np.array(quaternion, dtype=float)))
        self.last_rejection = verdict.message
        if verdict.kind != REANCHOR:
            del self._time_held[:-self.timeline.n_held]
            return 'time_jump'
        held, self._time_held = self._time_held[-len(verdict.held):], []
        first = min(t for t, _, _ in held)
        if self._stamps and first < self._stamps[-1]:
            self.clear()        # a timeline behind the old one replaces it
            self.timeline.judge(max(t for t, _, _ in held))
        elif self._stamps:
            self._breaks.add(first)   # one ahead continues it, never interpolated across the gap
        self._pending.clear()
        for t, p, q in sorted(held, key=lambda e: e[0]):
            self._store(t, p, q)
        return 'reanchored'

    def _insert(self, stamp, position, quaternion):
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise ValueError(f'pose stamp is not finite: {stamp}')
        timed = self._check_time(stamp, position, quaternion)
        if timed is not None:
            return timed
        if self._stamps and (self.max_speed is not None or self.max_angular_speed is not None):
            i = bisect_left(self._stamps, stamp)
            same = i < len(self._stamps) and self._stamps[i] == stamp
            # the neighbour in stamp order it must be consistent with: its predecessor, else its successor
            j = i - 1 if i > 0 else (i + 1 if same else i)
            reason = ''
            if j < len(self._stamps):
                reason = self._jump(self._stamps[j], self._positions[j], self._quaternions[j], stamp,
                                    position, quaternion)
            if reason:
                self.n_jumps += 1
                self.last_rejection = reason
                if self._pending and (stamp <= self._pending[-1][0]
                                      or self._jump(*self._pending[-1], stamp, position, quaternion)):
                    self._pending.clear()
                self._pending.append((stamp, np.array(position, dtype=float),
                                      np.array(quaternion, dtype=float)))
                if len(self._pending) < self.jump_persist:
                    return 'jump'
                pending, self._pending = self._pending, []
                self.n_relocalizations += 1
                first = pending[0][0]
                # forget anything at or after the re-localisation: it belongs to the old frame
                keep = bisect_left(self._stamps, first)
                del self._stamps[keep:]
                del self._positions[keep:]
                del self._quaternions[keep:]
                self._breaks = {b for b in self._breaks if b < first}
                if self._stamps:
                    self._breaks.add(first)
                for t, p, q in pending:
                    self._store(t, p, q)
                return 'relocalized'
            self._pending.clear()
        self._store(stamp, position, quaternion)
        return 'ok'

    def _store(self, stamp, position, quaternion):
        i = bisect_left(self._stamps, stamp)
        if i < len(self._stamps) and self._stamps[i] == stamp:
            self._positions[i] = np.array(position, dtype=float)
            self._quaternions[i] = np.array(quaternion, dtype=float)
        else:
            self._stamps.insert(i, stamp)
            self._positions.insert(i, np.array(position, dtype=float))
            self._quaternions.insert(i, np.array(quaternion, dtype=float))
        newest = self._stamps[-1]
        drop = 0
        while (len(self._stamps) - drop > self.max_poses
               or (len(self._stamps) - drop > 1 and self._stamps[drop] < newest - self.max_span_s)):
            drop += 1
        if drop:
            del self._stamps[:drop]
            del self._positions[:drop]
            del self._quaternions[:drop]
            if self._breaks:
                self._breaks = {b for b in self._breaks if b > self._stamps[0]}

    def at(self, stamp) -> Optional[Transform]:
        """
        Pose at ``stamp`` (s): lerp of positions and slerp of orientations between neighbours.

        Returns ``None`` when the buffer is empty, the stamp is not finite, or it lies more than
        ``tolerance_s`` outside the buffered span.
        """
        stamp = float(stamp)
        if not self._stamps or not math.isfinite(stamp):
            return None
        first, last = self._stamps[0], self._stamps[-1]
        if stamp <= first:
            if first - stamp > self.tolerance_s:
                return None
            return Transform.from_pose(self._positions[0], self._quaternions[0])
        if stamp >= last:
            if stamp - last > self.tolerance_s:
                return None
            return Transform.from_pose(self._positions[-1], self._quaternions[-1])
        i = bisect_left(self._stamps, stamp)
        t0, t1 = self._stamps[i - 1], self._stamps[i]
        if t1 in self._breaks and stamp != t1:
            # across a re-localisation: hold the nearer side within tolerance, never interpolate
            if stamp - t0 <= self.tolerance_s and stamp - t0 <= t1 - stamp:
                return Transform.from_pose(self._positions[i - 1], self._quaternions[i - 1])
            if t1 - stamp <= self.tolerance_s:
                return Transform.from_pose(self._positions[i], self._quaternions[i])
            return None
        f = (stamp - t0) / (t1 - t0)
        p = (1.0 - f) * self._positions[i - 1] + f * self._positions[i]
        q = slerp(self._quaternions[i - 1], self._quaternions[i], f)
        return Transform.from_pose(p, q)


def speed_of_sound(temperature_c=None):
    """
    Speed of sound in dry air in m/s: 331.3 * sqrt(1 + T / 273.15), or 343.0 when ``T`` is None.

    ``temperature_c`` is the air temperature in degrees Celsius; raises ``ValueError`` when it is
    not finite or at/below absolute zero.
    """
    if temperature_c is None:
        return 343.0
    t = float(temperature_c)
    if not math.isfinite(t) or t <= -273.15:
        raise ValueError(f'air temperature must be finite and above -273.15 degC, got {temperature_c}')
    return 331.3 * math.sqrt(1.0 + t / 273.15)
