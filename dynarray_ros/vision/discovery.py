# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Microphone discovery: turn in place until every expected wireless microphone has been seen.

The rotate-until-seen logic of the ``mic_discovery`` node (and of the evaluation's experiment B), free of
ROS: feed it the robot's yaw (rad, from odometry) and the names of the microphones the visual localizer
reported; it answers with the angular velocity to command (rad/s about base +z). It stops when every
expected microphone has been seen, or when the robot has turned a full turn (integrated, unwrapped yaw)
and a short grace period for in-flight detections found no more, or when ``timeout_s`` passed.
"""

from dataclasses import dataclass, field
import math
from typing import Iterable, List, Optional

ROTATING, DONE = 'rotating', 'done'


def wrap(a):
    """Wrap an angle (rad) to [-pi, pi)."""
    return (float(a) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class DiscoveryReport:
    """
    Outcome of a discovery.

    Attributes
    ----------
    found : list of str
        Expected microphones that were seen, in the order they were first seen.
    missing : list of str
        Expected microphones never seen.
    unexpected : list of str
        Names seen that the array file does not list as wireless microphones.
    turned_rad : float
        Total rotation, rad (unsigned).
    duration_s : float
        From the first update to the end, s.
    reason : str
        'all found', 'full turn' or 'timeout'.
    first_seen : dict[str, float]
        Stamp (s) each microphone was first seen.

    """

    found: List[str] = field(default_factory=list)
    missing: List[str] = field(default_factory=list)
    unexpected: List[str] = field(default_factory=list)
    turned_rad: float = 0.0
    duration_s: float = 0.0
    reason: str = ''
    first_seen: dict = field(default_factory=dict)

    def to_dict(self):
        """Plain dict (JSON-serialisable)."""
        return {'found': list(self.found), 'missing': list(self.missing), 'unexpected': list(self.unexpected),
                'turned_rad': round(float(self.turned_rad), 4),
                'duration_s': round(float(self.duration_s), 3),
                'reason': self.reason, 'first_seen': {k: round(v, 3) for k, v in self.first_seen.items()},
                'complete': not self.missing}


class DiscoveryController:
    """
    Rotate-until-seen state machine.

    Parameters
    ----------
    expected : iterable of str
        Names of the wireless microphones to find (the array file's fiducial microphones).
    angular_speed : float
        Commanded turn rate, rad/s (sign = direction; non-zero).
    full_turn : float
        Rotation after which the search gives up, rad (default 2 pi).
    grace_s : float
        After the full turn, keep still this long (s) for detections of the last images still being
        processed, then finish.
    timeout_s : float
        Give up after this long (s) whatever the rotation (e.g. the robot cannot turn).

    """

    def __init__(self, expected: Iterable[str], angular_speed=0.5, full_turn=2.0 * math.pi, grace_s=1.0,
                 timeout_s=120.0):
        self.expected = list(dict.fromkeys(str(n) for n in expected))
        if not self.expected:
            raise ValueError('no wireless microphone to discover: the array file lists no fiducial '
                             'microphone')
        self.angular_speed = float(angular_speed)
        if not (math.isfinite(self.angular_speed) and self.angular_speed != 0.0):
            raise ValueError(f'angular_speed must be a non-zero finite rad/s, got {angular_speed}')
        self.full_turn = float(full_turn)
        if not self.full_turn > 0:
            raise ValueError(f'full_turn must be > 0 rad, got {full_turn}')
        self.grace_s = float(grace_s)
        self.timeout_s = float(timeout_s)
        if not (self.grace_s >= 0 and self.timeout_s > 0):
            raise ValueError('grace_s must be >= 0 s and timeout_s > 0 s')
        self.state = ROTATING
        self.turned = 0.0
        self._last_yaw = None
        self._start = None
        self._turn_done_at = None
        self._end = None
        self.first_seen = {}
        self.unexpected = []
        self.reason = ''

    @property
    def done(self):
        """True once the search has finished (the robot must stand still)."""
        return self.state == DONE

    @property
    def found(self):
        """Expected microphones seen so far, in the order they were first seen."""
        return [n for n in self.first_seen]

    @property
    def missing(self):
        """Expected microphones not seen yet."""
        return [n for n in self.expected if n not in self.first_seen]

    def saw(self, names: Iterable[str], stamp: float):
        """Record microphones reported by the visual localizer at ``stamp`` (s)."""
        for n in names:
            n = str(n)
            if n in self.expected:
                self.first_seen.setdefault(n, float(stamp))
            elif n not in self.unexpected:
                self.unexpected.append(n)

    def update(self, stamp: float, yaw: Optional[float]) -> float:
        """
        Advance with the robot yaw (rad, None when no odometry yet) at ``stamp`` (s).

        Returns the angular velocity to command now, rad/s (0.0 once done).
        """
        stamp = float(stamp)
        if self._start is None:
            self._start = stamp
        if self.state == DONE:
            return 0.0
        if yaw is not None and math.isfinite(yaw):
            if self._last_yaw is not None:
                self.turned += abs(wrap(yaw - self._last_yaw))
            self._last_yaw = float(yaw)
        if not self.missing:
            return self._finish(stamp, 'all found')
        if stamp - self._start >= self.timeout_s:
            return self._finish(stamp, 'timeout')
        if self.turned >= self.full_turn:
            if self._turn_done_at is None:
                self._turn_done_at = stamp
            if stamp - self._turn_done_at >= self.grace_s:
                return self._finish(stamp, 'full turn')
            return 0.0
        return self.angular_speed

    def _finish(self, stamp, reason):
        self.state = DONE
        self.reason = reason
        self._end = stamp
        return 0.0

    def report(self) -> DiscoveryReport:
        """Return what was found so far (final once ``done``)."""
        end = self._end if self._end is not None else self._start
        return DiscoveryReport(found=self.found, missing=self.missing, unexpected=list(self.unexpected),
                               turned_rad=self.turned, duration_s=0.0 if end is None else end - self._start,
                               reason=self.reason, first_seen=dict(self.first_seen))
