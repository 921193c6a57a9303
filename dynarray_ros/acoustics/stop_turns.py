# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Turning in place at each recording stop: the headings a robot records at, and its packets per heading.

Why: a robot's microphone pair on a horizontal axis measures one time difference per stop, i.e. the
cosine of the angle between the source and the pair's axis, ``cos(el) cos(az - yaw)`` (azimuth ``az``
and elevation ``el`` of the source seen from the pair, ``yaw`` the axis's heading): a cone around the
axis, the same for every azimuth mirrored across it.  Recording part of a stop's packets after turning
the robot by 90 degrees adds ``cos(el) sin(az - yaw)`` from the same place: the two give the source's
azimuth without the mirror ambiguity, and ``cos(el)``.  Four stops at one heading each leave four cones
that often meet at a grazing angle; four stops at two headings each leave eight.  With ``headings`` N
and ``turn`` pi / N the axis takes N directions evenly spread over half a turn (a pair measures at
``yaw + pi`` what it measures at ``yaw``, negated), so no source is within ``pi / (2 N)`` of broadside
at more than one of them unless it is nearly above or below the stop (``docs/evaluation.md``: 5 headings
serve a robot's own pair best).  The recording time at a stop stays the same (its packets are split
between the headings), so only the turn costs time (about 3 s for 90 degrees at 0.5 rad/s).

The plan is what a user's motion code follows: at a stop reached with heading ``yaw``, record
``packets_per_heading(n)[j]`` packets at ``headings(yaw)[j]`` for each ``j`` in turn.  The localizer
needs nothing else: every packet carries its microphone positions (the robot pose at its stamp).
"""

from dataclasses import dataclass
import math
from typing import ClassVar, List

from dynarray_ros.core.tunables import check_settings, tunable


def _wrap(angle):
    """Angle (rad) wrapped to [-pi, pi)."""
    return (float(angle) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class StopTurnSettings:
    """How a robot turns in place at each recording stop (``StopTurns``; set in code, read by no node)."""

    SECTION: ClassVar[str] = 'stop_turns'
    headings: int = tunable(1, 'headings recorded at each stop, the first the arrival heading (1: no turn)',
                            lo=1, hi=8)
    turn: float = tunable(math.pi / 2, 'turn from one heading to the next (pi/2: the pair axis turned '
                                       'square to its first direction)', 'rad', lo=-math.pi, hi=math.pi)

    def __post_init__(self):
        """Check every field against its declaration, then that a turn is given when there is one."""
        check_settings(self)
        if self.headings > 1 and abs(self.turn) < math.radians(1.0):
            raise ValueError(f'turn {self.turn:g} rad is no turn: {self.headings} headings would repeat one')


class StopTurns:
    """
    The headings and packet split of a stop (module docstring).

    Parameters
    ----------
    settings : StopTurnSettings

    """

    def __init__(self, settings: StopTurnSettings = StopTurnSettings()):
        if not isinstance(settings, StopTurnSettings):
            raise TypeError(f'settings must be StopTurnSettings, got {type(settings).__name__}')
        self.settings = settings

    def headings(self, arrival_yaw) -> List[float]:
        """Headings (rad, in [-pi, pi)) to record at, in order, at a stop reached with ``arrival_yaw``."""
        yaw = float(arrival_yaw)
        if not math.isfinite(yaw):
            raise ValueError(f'arrival_yaw must be finite, got {arrival_yaw}')
        return [_wrap(yaw + j * self.settings.turn) for j in range(self.settings.headings)]

    def packets_per_heading(self, n_packets) -> List[int]:
        """
        Split a stop's ``n_packets`` between its headings: list (headings,) of counts summing to it.

        The counts differ by at most one, the larger first; ``n_packets`` must be at least the number of
        headings (a heading without a packet would be a turn for nothing).
        """
        n = int(n_packets)
        k = self.settings.headings
        if n < k:
            raise ValueError(f'{n} packets cannot be split between {k} headings')
        return [n // k + (1 if j < n % k else 0) for j in range(k)]

    def total_turn(self) -> float:
        """Rotation (rad, unsigned) the robot makes at each stop."""
        return abs(self.settings.turn) * (self.settings.headings - 1)
