# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What a node does with each decoded odometry pose: check its frame, buffer it, report what the buffer refused.

Poses go into a `core.geometry.PoseBuffer`, which refuses an implausible jump and accepts one that
persisted as a re-localisation. `OdometryIntake` reports a pose in another frame than the world frame
(used as if it were), a refused jump and a re-localisation through ``warn(key, message)`` (the node's
throttled, counted warning) and counts the poses taken in a ``core.diagnostics.Diagnostics``. Adding runs
under the node's lock (:meth:`OdometryIntake.add`), reporting after it (:meth:`OdometryIntake.report`), so
no log is written while the lock is held. Stamps in s.
"""

from typing import Callable

from dynarray_ros.core.geometry import PoseBuffer

#: `PoseBuffer.add` outcomes
OK, JUMP, RELOCALIZED = 'ok', 'jump', 'relocalized'


class OdometryIntake:
    """
    Odometry into a pose buffer, with the warnings a node reports (module docstring).

    Parameters
    ----------
    poses : PoseBuffer
        Where accepted poses go (the node reads it under the same lock).
    world_frame : str
        The frame odometry is expected in.
    diag : core.diagnostics.Diagnostics
        Counts 'odometry messages' (poses accepted).
    warn : callable(key, message)
        The node's warning.

    """

    def __init__(self, poses: PoseBuffer, world_frame: str, diag, warn: Callable[[str, str], None]):
        self.poses = poses
        self.world_frame = world_frame
        self.diag = diag
        self.warn = warn
        self._rejection = ''

    def check_frame(self, frame_id: str):
        """Warn when ``frame_id`` is set and is not the world frame (the pose is used as if it were)."""
        if frame_id and frame_id != self.world_frame:
            self.warn('odometry in wrong frame', f'odometry frame {frame_id!r} is not the world '
                      f'frame {self.world_frame!r}; used as if it were')

    def add(self, stamp: float, transform) -> str:
        """Buffer a pose (under the node's lock); return the `PoseBuffer.add` outcome for `report`."""
        outcome = self.poses.add(stamp, transform)
        self._rejection = self.poses.last_rejection
        return outcome

    def report(self, stamp: float, outcome: str):
        """Warn about a refused jump or a re-localisation of the pose at ``stamp``, count an accepted one."""
        if outcome == JUMP:
            self.warn('odometry jumps', f'odometry refused: {self._rejection} at stamp {stamp:.6f} s')
            return
        if outcome == RELOCALIZED:
            self.warn('odometry relocalizations', f'odometry re-localised: the jump persisted '
                      f'({self._rejection}); accepted, no pose is interpolated across it')
        self.diag.count('odometry messages')
