# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.odometry_intake: the world frame fixed by the poses, poses buffered, jumps and re-localisations."""

import numpy as np

from dynarray_ros.core.diagnostics import Diagnostics
from dynarray_ros.core.geometry import PoseBuffer, Transform
from dynarray_ros.core.odometry_intake import JUMP, OdometryIntake, OK, RELOCALIZED


def _intake():
    warnings = []
    intake = OdometryIntake(PoseBuffer(jump_persist=2), 'odom', Diagnostics('test'),
                            lambda *w: warnings.append(w))
    return intake, warnings


def _at(x):
    return Transform.from_pose(np.array([x, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))


def test_poses_in_the_world_frame_are_buffered_and_counted():
    intake, warnings = _intake()
    intake.check_frame('odom')
    intake.check_frame('')                       # no frame: taken as the world frame
    for t in (0.0, 0.1):
        outcome = intake.add(t, _at(0.1 * t))
        intake.report(t, outcome)
        assert outcome == OK
    assert warnings == [] and intake.diag.counters['odometry messages'] == 2 and len(intake.poses) == 2
    assert intake.world_frame == 'odom'
    assert not intake.check_frame('map')
    assert warnings == [('odometry in wrong frame', "pose frame 'map' is not the world frame 'odom' of the "
                         'poses before it; pose refused')]


def test_the_first_pose_fixes_the_world_frame_and_a_difference_is_warned_each_time():
    intake, warnings = _intake()
    assert intake.world_frame == 'odom' and intake.fixed_frame is None   # the array file's, until a pose
    assert intake.check_frame('map') and intake.world_frame == 'map'
    assert intake.check_frame('map')
    assert warnings == [('pose frame is not frames.world', "pose frame 'map' differs from the array file's "
                         "frames.world 'odom'; the world frame is 'map'")] * 2
    assert not intake.check_frame('odom') and not intake.check_frame('')   # '' is frames.world
    assert [w[0] for w in warnings[2:]] == ['odometry in wrong frame'] * 2
    assert intake.world_frame == 'map'


def test_a_jump_is_refused_and_a_persisting_one_accepted_with_warnings():
    intake, warnings = _intake()
    intake.report(0.0, intake.add(0.0, _at(0.0)))
    outcome = intake.add(0.1, _at(50.0))         # 50 m in 0.1 s
    assert outcome == JUMP
    intake.report(0.1, outcome)
    key, message = warnings[-1]
    assert key == 'odometry jumps' and message.startswith('odometry refused: odometry jump: ')
    assert message.endswith(' at stamp 0.100000 s') and intake.diag.counters['odometry messages'] == 1
    outcome = intake.add(0.2, _at(50.0))         # the jump persists: a re-localisation
    assert outcome == RELOCALIZED
    intake.report(0.2, outcome)
    assert warnings[-1][0] == 'odometry relocalizations' and 'the jump persisted (odometry jump' in \
        warnings[-1][1]
    assert intake.diag.counters['odometry messages'] == 2


def test_a_far_future_pose_is_refused_warned_and_a_looped_timeline_re_anchors():
    from dynarray_ros.core.odometry_intake import REANCHORED, TIME_JUMP
    intake, warnings = _intake()
    for k in range(20):
        assert intake.add(100.0 + 0.05 * k, _at(0.0)) == OK
    outcome = intake.add(1e9, _at(0.0))
    intake.report(1e9, outcome)
    assert outcome == TIME_JUMP and warnings[-1][0] == 'odometry time jumps'
    assert 'ahead' in warnings[-1][1] and intake.poses.n_time_jumps == 1
    assert intake.add(101.0, _at(0.0)) == OK and intake.poses.at(100.5) is not None  # good poses still used
    # a replay that loops back 100 s: refused twice, then re-anchored on the third pose
    outcomes = [intake.add(1.0 + 0.05 * k, _at(0.0)) for k in range(4)]
    assert outcomes == [TIME_JUMP, TIME_JUMP, REANCHORED, OK]
    intake.report(1.1, REANCHORED)
    assert warnings[-1][0] == 'odometry re-anchors' and intake.diag.get('odometry messages') == 1
    assert intake.poses.span == (1.0, 1.15) and intake.poses.at(1.07) is not None
