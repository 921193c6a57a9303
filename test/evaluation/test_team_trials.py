# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
A robot team on reverberant scenes, through the team core and the byte layout (the quick form of
``bench/team.py``, scenes 0-2 of its 10): 3 robots, each with its own 2 microphones in its own third of
the room. The bench measured over scenes 0-9: alone 1.54 / 0.71 / 0.66 m, team 0.20 m (robot
microphones only); with 2 wireless microphones known to robot 1: team 0.03 m.
"""

import math

import numpy as np
import pytest

from dynarray_ros.evaluation import team_trials

SEEDS = (0, 1, 2)


@pytest.fixture(scope='module')
def outcomes():
    out = {False: [], True: []}
    for seed in SEEDS:
        recorded = team_trials.record_team(seed)
        for wireless in (False, True):
            out[wireless].append(team_trials.run_team_scene(*recorded, wireless=wireless))
    return out


def test_robots_tour_their_own_sectors_of_one_room():
    per_robot = team_trials.robot_scenes(5)
    assert len({tuple(s.source_position) for s in per_robot}) == 1
    assert [len(s.wireless_names) for s in per_robot] == [2, 0, 0]
    angles = [[math.atan2(p[1], p[0]) for p in s.robot_poses] for s in per_robot]
    centre = angles[0][0]
    for r, a in enumerate(angles):
        want = centre + 2 * math.pi * r / 3
        assert all(abs(math.remainder(v - want, 2 * math.pi)) <= math.pi / 3 + 1e-9 for v in a), r


def test_the_team_beats_every_robot_alone_and_meets_the_targets(outcomes):
    alone = np.array([[r.alone_error for r in o.robots] for o in outcomes[False]])
    team = np.array([o.team_error for o in outcomes[False]])
    assert np.all(team.mean() < alone.mean(axis=0)), (team, alone)
    assert team.mean() <= 0.25
    assert np.mean([o.team_error for o in outcomes[True]]) <= 0.10


def test_every_robot_holds_the_same_team_estimate(outcomes):
    """Each robot's team grid and floor store hold the same evidence (own + team-mates')."""
    for o in outcomes[False] + outcomes[True]:
        estimates = np.array([r.team_estimate for r in o.robots])
        # a robot's own evidence is exact and its team-mates' quantized, so the refined points may differ
        # by steps of the 1 cm local search; measured at most 0.02 m (scene 0, robot microphones only;
        # 0.01 m with 3 subdivisions), within one spacing of the 2.5 cm sub-cell lattice
        assert np.abs(estimates - estimates[0]).max() < 0.025, o.seed


def test_increments_fit_the_network_budget(outcomes):
    """<= 1 Mbit/s per robot: increments of the 108000-cell grid about every 0.93 s, plus snapshots."""
    interval = team_trials.INTERVAL_PACKETS * 2048 / 11025.0
    for o in outcomes[False] + outcomes[True]:
        for r in o.robots:
            assert max(r.increment_bytes) * 8 / interval < 1e6
