# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
One discovery search as a node runs it: odometry and sightings in, turn commands and a verdict out.

:class:`DiscoverySearch` wraps a :class:`~dynarray_ros.vision.discovery.DiscoveryController` with what
a live robot needs around it, on one monotonic clock (s): it does not turn before odometry has arrived
and ``start_delay_s`` has passed since the first one, fails when no odometry came within
``odom_timeout_s`` or it stopped for that long, and names sightings that carry only a channel after the
array file's microphone on that channel. When it ends, :attr:`DiscoverySearch.result` holds the
controller's report (as a dict) with the reason of a failure in place of the controller's.
"""

from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Tuple

from dynarray_ros.vision.discovery import DiscoveryController

WAITING_FOR_ODOMETRY = 'waiting for odometry'
SEARCHING = 'searching'
DONE = 'done'


@dataclass(frozen=True)
class SearchStep:
    """
    What to do at one control tick.

    ``angular``: rad/s to command now, or None to command nothing (waiting, or done); ``finished``: the
    reason when the search ended at this tick (else ''); ``failed``: whether that end is a failure.
    """

    angular: Optional[float] = None
    finished: str = ''
    failed: bool = False


class DiscoverySearch:
    """
    A rotate-until-seen search guarded by odometry (see the module docstring).

    Parameters
    ----------
    controller : DiscoveryController
        The search proper.
    names_by_channel : dict[int, str]
        Microphone name of each wireless channel (for sightings without a name).
    start_s : float
        Monotonic time the search starts, s.

    """

    def __init__(self, controller: DiscoveryController, names_by_channel: Dict[int, str], start_s: float):
        self.controller = controller
        self.names_by_channel = dict(names_by_channel)
        self.start_s = float(start_s)
        self.yaw = None
        self._odom_s = None
        self._first_odom_s = None
        self.result = None
        self.failure = None

    @property
    def state(self) -> str:
        """`WAITING_FOR_ODOMETRY`, `SEARCHING` or `DONE`."""
        if self.result is not None:
            return DONE
        return WAITING_FOR_ODOMETRY if self.yaw is None else SEARCHING

    def odometry(self, yaw: float, now_s: float) -> None:
        """Record the robot's yaw (rad about world +z) received at ``now_s``."""
        self.yaw = float(yaw)
        self._odom_s = float(now_s)
        if self._first_odom_s is None:
            self._first_odom_s = self._odom_s

    def sighting(self, located: Iterable[Tuple[str, int]], now_s: float) -> List[str]:
        """Record microphones ``(name, channel)`` seen at ``now_s``; return those found for the first time."""
        names = [name or self.names_by_channel.get(channel, f'channel {channel}')
                 for name, channel in located]
        before = set(self.controller.found)
        self.controller.saw(names, now_s - self.start_s)
        return [n for n in self.controller.found if n not in before]

    def step(self, now_s: float, odom_timeout_s: float, start_delay_s: float) -> SearchStep:
        """Decide the command at ``now_s`` (s); ends the search on a verdict (see :attr:`result`)."""
        if self.result is not None:
            return SearchStep()
        if self.yaw is None:
            if now_s - self.start_s > odom_timeout_s:
                return self._finish(f'no odometry within {odom_timeout_s:g} s', failed=True)
            return SearchStep()
        if now_s - self._odom_s > odom_timeout_s:
            return self._finish(f'odometry stopped for more than {odom_timeout_s:g} s', failed=True)
        if now_s - self._first_odom_s < start_delay_s:
            return SearchStep()
        w = self.controller.update(now_s - self.start_s, self.yaw)
        if self.controller.done:
            return self._finish(self.controller.reason)
        return SearchStep(angular=float(w))

    def _finish(self, reason: str, failed: bool = False) -> SearchStep:
        report = self.controller.report().to_dict()
        if failed:
            report['reason'] = reason
            self.failure = reason
        self.result = report
        return SearchStep(finished=reason, failed=failed)
