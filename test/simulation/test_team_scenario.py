# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Team scenarios: each robot's own start and tour in one room, its own noise, the shared scene."""

from pathlib import Path

import numpy as np
import pytest

from dynarray_ros.core.array_config import load_array_config
from dynarray_ros.simulation.simulation_scenario import (default_scenario_file, load_scenario,
                                                         parse_scenario, ScenarioError, SimulatedWorld)

ROOT = Path(__file__).resolve().parents[2]
PACKET = 2048


def _team_dict():
    return {
        'room': {'dimensions': [6.0, 5.0, 3.0], 'origin': [-3.0, -2.5, 0.0], 'rt60': 0.2},
        'source': {'position': [1.0, 0.5, 1.0]},
        'robot': {'max_linear_speed': 0.4},
        'team': [{'start': {'position': [-1.0, 0.0], 'yaw': 0.5},
                  'tour': [{'position': [0.0, 0.0], 'yaw': 0.0, 'dwell': 1.0}]},
                 {'start': {'position': [2.0, -2.0], 'yaw': 1.5},
                  'tour': [{'position': [2.5, -1.5], 'yaw': 2.0, 'dwell': 0.5},
                           {'position': [1.5, -2.0], 'yaw': 1.5, 'dwell': 0.5}]}],
    }


def test_each_robot_gets_its_start_and_tour_and_shares_the_rest():
    sc = parse_scenario(_team_dict())
    assert sc.team_size == 2
    r1 = sc.for_robot(1)
    assert r1.robot.start_position.tolist() == [2.0, -2.0] and r1.robot.start_yaw == 1.5
    assert [s.position.tolist() for s in r1.tour] == [[2.5, -1.5], [1.5, -2.0]]
    assert r1.robot.max_linear_speed == 0.4 and r1.source is sc.source and r1.room is sc.room
    assert sc.for_robot(0).tour[0].dwell_s == 1.0
    with pytest.raises(ScenarioError, match='robot index 2'):
        sc.for_robot(2)


def test_a_single_robot_scenario_is_its_own_robot_0():
    sc = load_scenario(default_scenario_file(), load_array_config(ROOT / 'config' / 'array.yaml'))
    assert sc.team_size == 1 and sc.for_robot(0) is sc
    with pytest.raises(ScenarioError):
        sc.for_robot(1)


@pytest.mark.parametrize('mutate, key', [
    (lambda d: d['team'][1].pop('start'), 'team[1].start'),
    (lambda d: d['team'][0]['start'].update(position=[9.0, 0.0]), 'team[0].start.position'),
    (lambda d: d['team'][1]['tour'][0].update(position=[9.0, 0.0]), 'team[1].tour[0].position'),
    (lambda d: d.update(team={'start': {}}), 'team'),
    (lambda d: d['team'].append(3), 'team[2]'),
])
def test_malformed_team_is_refused_naming_the_key(mutate, key):
    d = _team_dict()
    mutate(d)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert str(info.value).startswith(key)


def test_team_robots_hear_the_same_source_with_their_own_noise():
    cfg = load_array_config(ROOT / 'config' / 'array.yaml')
    sc = load_scenario(ROOT / 'config' / 'scenario_team.yaml', cfg)
    assert sc.team_size == 3
    worlds = [SimulatedWorld(sc.for_robot(k), cfg, run_tour=False, robot_index=k) for k in range(2)]
    pose = worlds[0].base_transform()
    # at the same pose the two robots differ only by their noise: same source, room and wireless mics
    a, b = (w.render_audio(0.0, PACKET, pose) for w in worlds)
    assert a.shape == b.shape and not np.array_equal(a, b)
    coherence = np.corrcoef(a[:, 0], b[:, 0])[0, 1]
    assert coherence > 0.5, coherence
    # robot 0 of a team is rendered exactly as a single robot at that start would be
    single = SimulatedWorld(sc.for_robot(0), cfg, run_tour=False)
    assert np.array_equal(single.render_audio(0.0, PACKET, pose), worlds[0].render_audio(0.0, PACKET, pose))
