# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""core.stall_watch: input received but none used for the timeout is a stall, with its reason."""

from dynarray_ros.core.stall_watch import StallWatch


def test_input_unused_for_the_timeout_is_a_stall_until_one_is_used():
    w = StallWatch('audio packets')
    assert w.check(100.0, 10.0) is None and w.amount(100.0) == ''
    w.received(100.0)
    w.received(105.0)
    assert w.check(109.0, 10.0) is None
    msg = w.check(110.5, 10.0, 'the head packet waits for image progress')
    assert msg == ('stalled: audio packets received but none used for stall_timeout (10 s): the head '
                   'packet waits for image progress')
    assert w.check(111.0, 10.0, 'the head packet waits for image progress') == msg   # one condition
    assert w.amount(111.0) == '2 audio packets unused for 11.0 s' and w.n_stalls == 1
    w.used(112.0)
    assert w.check(130.0, 10.0) is None
    w.received(131.0)
    assert w.check(141.0, 10.0) and w.n_stalls == 2


def test_input_used_in_time_is_no_stall():
    w = StallWatch('images')
    for t in range(100):
        w.received(float(t))
        w.used(t + 0.5)
        assert w.check(t + 0.6, 1.0) is None
