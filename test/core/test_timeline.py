# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.timeline: a stamp far ahead or behind is held; a consistent new timeline re-anchors."""

import pytest

from dynarray_ros.core.timeline import AHEAD, BEHIND, OK, REANCHOR, Timeline


def test_stamps_within_the_limits_advance_the_newest():
    t = Timeline('odometry', max_ahead_s=5.0, max_behind_s=30.0)
    assert t.judge(100.0).kind == OK and t.newest == 100.0
    assert t.judge(104.0).kind == OK and t.judge(80.0).kind == OK   # out of order within the span
    assert t.newest == 104.0


def test_a_single_absurd_stamp_is_refused_and_never_moves_the_timeline():
    t = Timeline('odometry', 5.0, 30.0, confirm=3)
    t.judge(100.0)
    v = t.judge(1e9)
    assert v.kind == AHEAD and not v.take and 'odometry stamp' in v.message and 'ahead' in v.message
    assert t.judge(100.1).kind == OK          # a good stamp forgets the candidate
    assert t.judge(1e9 + 0.1).kind == AHEAD and t.judge(100.2).kind == OK
    assert t.judge(1.0).kind == BEHIND and t.newest == 100.2
    assert t.counts == {AHEAD: 2, BEHIND: 1, REANCHOR: 0}


@pytest.mark.parametrize('start', [10.0, 5000.0])
def test_a_consistent_new_timeline_re_anchors_after_confirm_stamps(start):
    t = Timeline('audio', 5.0, 30.0, confirm=3)
    t.judge(1000.0)
    verdicts = [t.judge(start + 0.1 * k) for k in range(4)]
    assert [v.kind for v in verdicts] == [AHEAD if start > 1000 else BEHIND] * 2 + [REANCHOR, OK]
    assert verdicts[2].held == (start, start + 0.1, start + 0.2) and verdicts[2].take
    assert 're-anchored' in verdicts[2].message
    assert t.newest == pytest.approx(start + 0.3)


def test_inconsistent_candidates_start_a_new_run():
    t = Timeline('x', 5.0, 5.0, confirm=2)
    t.judge(100.0)
    assert t.judge(1000.0).kind == AHEAD and t.n_held == 1
    assert t.judge(5000.0).kind == AHEAD and t.n_held == 1    # far from the other candidate
    assert t.judge(5001.0).kind == REANCHOR


def test_limits_are_checked():
    with pytest.raises(ValueError):
        Timeline('x', 0.0, 1.0)
    with pytest.raises(ValueError):
        Timeline('x', 1.0, 1.0, confirm=0)
