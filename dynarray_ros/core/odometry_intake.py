# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
What a node does with each decoded robot pose: fix the world frame, buffer it, report what was refused.

The world frame rule, in this one place: **the pose message's frame is the world frame**. The robot pose
(world <- base) comes from nav_msgs/Odometry, geometry_msgs/PoseWithCovarianceStamped or PoseStamped (the
nodes' ``pose_type``); the header ``frame_id`` of the first pose fixes the node's world frame, and every
output the node stamps is in it (``map`` for nav2's ``amcl_pose``, ``odom`` for wheel odometry). The array
file's ``frames.world`` is the expected frame: it is the world frame until the first pose arrives and the
frame of a pose with an empty ``frame_id``; a pose frame that differs from it is used, and warned
(``pose frame is not frames.world``) and counted with every such pose. A pose in another frame than the
one fixed is refused (``odometry in wrong frame``): one buffer never mixes two frames.

Poses go into a `core.geometry.PoseBuffer`, which refuses an implausible jump and accepts one that
persisted as a re-localisation, and refuses a stamp that jumped far ahead or behind until later poses
confirm the new timeline (then re-anchors: ``odometry re-anchors``). `OdometryIntake` reports the frames
above, a refused jump and a
re-localisation through ``warn(key, message)`` (the node's throttled, counted warning) and counts the poses
taken in a ``core.diagnostics.Diagnostics``. Adding runs under the node's lock
(:meth:`OdometryIntake.add`), reporting after it (:meth:`OdometryIntake.report`), so no log is written
while the lock is held. Stamps in s.
"""

from typing import Callable, Optional

from dynarray_ros.core.geometry import PoseBuffer

#: `PoseBuffer.add` outcomes
OK, JUMP, RELOCALIZED, TIME_JUMP, REANCHORED = 'ok', 'jump', 'relocalized', 'time_jump', 'reanchored'
#: outcomes whose pose was refused (it covers no stamp)
REFUSED = (JUMP, TIME_JUMP)


class OdometryIntake:
    """
    Robot poses into a pose buffer, with the world frame and the warnings a node reports (module docstring).

    Parameters
    ----------
    poses : PoseBuffer
        Where accepted poses go (the node reads it under the same lock).
    expected_frame : str
        The array file's ``frames.world``: the world frame until a pose fixes it.
    diag : core.diagnostics.Diagnostics
        Counts 'odometry messages' (poses accepted).
    warn : callable(key, message)
        The node's warning.
    on_fixed : callable(), optional
        Called once, when the world frame is fixed (by :meth:`check_frame`).

    """

    def __init__(self, poses: PoseBuffer, expected_frame: str, diag, warn: Callable[[str, str], None],
                 on_fixed: Optional[Callable[[], None]] = None):
        self.poses = poses
        self.expected_frame = expected_frame
        self.diag = diag
        self.warn = warn
        self.on_fixed = on_fixed
        self.fixed_frame: Optional[str] = None
        self._rejection = ''

    @property
    def world_frame(self) -> str:
        """The frame of the poses taken (the first one fixed it), else the expected frame."""
        return self.expected_frame if self.fixed_frame is None else self.fixed_frame

    def check_frame(self, frame_id: str) -> bool:
        """
        Judge the frame of a pose: True to take the pose, False when it is refused (warned).

        An empty ``frame_id`` is the expected frame. The first pose fixes the world frame; a frame other
        than the expected one is warned and counted with every pose; one other than the fixed one refused.
        """
        frame = frame_id or self.expected_frame
        if self.fixed_frame is None:
            self.fixed_frame = frame
            if self.on_fixed is not None:
                self.on_fixed()
        if frame != self.fixed_frame:
            self.warn('odometry in wrong frame', f'pose frame {frame!r} is not the world frame '
                      f'{self.fixed_frame!r} of the poses before it; pose refused')
            return False
        if frame != self.expected_frame:
            self.warn('pose frame is not frames.world', f'pose frame {frame!r} differs from the array '
                      f'file\'s frames.world {self.expected_frame!r}; the world frame is {frame!r}')
        return True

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
        if outcome == TIME_JUMP:
            self.warn('odometry time jumps', f'odometry refused: {self._rejection}')
            return
        if outcome == REANCHORED:
            self.warn('odometry re-anchors', f'odometry accepted: {self._rejection}')
        if outcome == RELOCALIZED:
            self.warn('odometry relocalizations', f'odometry re-localised: the jump persisted '
                      f'({self._rejection}); accepted, no pose is interpolated across it')
        self.diag.count('odometry messages')
