# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Pacing against a fake wall clock: waits, slowing down instead of bursting, the achieved rate."""

import math

import pytest

from dynarray_ros.simulation.real_time_pacer import MAX_LAG_S, RealTimePacer


class FakeWall:
    def __init__(self):
        self.now = 100.0
        self.slept = []

    def clock(self):
        return self.now

    def sleep(self, s):
        self.slept.append(s)
        self.now += s


def test_waits_until_each_time_is_due_at_the_rate():
    wall = FakeWall()
    pacer = RealTimePacer(2.0, wall.clock, wall.sleep)
    pacer.wait_for(1.0)
    assert wall.slept == [pytest.approx(0.5)] and wall.now == pytest.approx(100.5)
    pacer.wait_for(0.5)  # already due: no wait
    assert len(wall.slept) == 1


def test_falling_behind_slows_the_simulated_clock_instead_of_bursting():
    wall = FakeWall()
    pacer = RealTimePacer(1.0, wall.clock, wall.sleep)
    wall.now += 2.0 + 2 * MAX_LAG_S  # t = 2 is ready only 2 MAX_LAG_S after it was due
    pacer.wait_for(2.0)
    assert not wall.slept
    pacer.wait_for(3.0)  # re-anchored at t = 2: t = 3 is due one wall second later
    assert wall.slept == [pytest.approx(1.0)]


def test_achieved_rate_after_the_first_second():
    wall = FakeWall()
    pacer = RealTimePacer(5.0, wall.clock, wall.sleep)
    wall.now += 0.5
    pacer.done(2.5)
    assert math.isnan(pacer.achieved_rate)
    wall.now += 1.5
    pacer.done(6.0)
    assert pacer.achieved_rate == pytest.approx(3.0)
    with pytest.raises(ValueError, match='rate_factor'):
        RealTimePacer(0.0)
