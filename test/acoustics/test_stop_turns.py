# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Turning at each stop: the headings, the packet split, and the settings' checks."""

import math

import pytest

from dynarray_ros.acoustics.stop_turns import StopTurns, StopTurnSettings
from dynarray_ros.core.tunables import TunableError


def test_one_heading_is_the_arrival_heading_and_every_packet():
    plan = StopTurns()
    assert plan.headings(0.3) == [pytest.approx(0.3)]
    assert plan.packets_per_heading(10) == [10]
    assert plan.total_turn() == 0.0


def test_two_headings_turn_the_pair_square_and_wrap():
    plan = StopTurns(StopTurnSettings(headings=2))
    first, second = plan.headings(3.0)
    assert first == pytest.approx(3.0)
    # 3 + pi/2 is past +pi: wrapped into [-pi, pi)
    assert second == pytest.approx(3.0 + math.pi / 2 - 2 * math.pi)
    assert -math.pi <= second < math.pi
    assert plan.packets_per_heading(10) == [5, 5]
    assert plan.total_turn() == pytest.approx(math.pi / 2)


def test_an_uneven_split_gives_the_first_headings_one_more_and_keeps_every_packet():
    plan = StopTurns(StopTurnSettings(headings=3, turn=-math.pi / 3))
    assert plan.packets_per_heading(10) == [4, 3, 3]
    assert sum(plan.packets_per_heading(11)) == 11
    h = plan.headings(0.0)
    assert h == [pytest.approx(0.0), pytest.approx(-math.pi / 3), pytest.approx(-2 * math.pi / 3)]
    assert plan.total_turn() == pytest.approx(2 * math.pi / 3)


def test_fewer_packets_than_headings_and_bad_yaws_are_refused():
    plan = StopTurns(StopTurnSettings(headings=4))
    with pytest.raises(ValueError, match='cannot be split'):
        plan.packets_per_heading(3)
    with pytest.raises(ValueError, match='finite'):
        plan.headings(math.nan)


def test_settings_refuse_out_of_range_values_and_a_turn_of_nothing():
    with pytest.raises(TunableError):
        StopTurnSettings(headings=0)
    with pytest.raises(TunableError):
        StopTurnSettings(turn=4.0)
    with pytest.raises(ValueError, match='no turn'):
        StopTurnSettings(headings=2, turn=0.0)
    assert StopTurnSettings(headings=1, turn=0.0).headings == 1
    with pytest.raises(TypeError):
        StopTurns({'headings': 2})
