# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
``demo --robots 2`` through the installed executables: two simulators in /robot1 and /robot2 (one room,
source and pair of wireless microphones; each robot its own tour, 2 microphones and camera), each
robot's mic_localizer and team-mode source_localizer, robot 2's clock 1 s ahead. Short tours (the team
scenario's first 2 stops of robots 1 and 2), so the run takes about a minute.
"""

from pathlib import Path
import re

import pytest
import yaml

pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[2]
STOPS = 2
TOLERANCE_M = 0.25
# wall s for the whole demo (about 60-90 s on 2 loaded cores)
DEMO_TIMEOUT_S = 300


def _short_team_scenario(tmp_path):
    doc = yaml.safe_load((ROOT / 'config' / 'scenario_team.yaml').read_text(encoding='utf-8'))
    doc['team'] = [dict(robot, tour=robot['tour'][:STOPS]) for robot in doc['team'][:2]]
    path = tmp_path / 'team.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_demo_runs_two_simulated_robots_in_their_namespaces_to_a_team_estimate(ros_process, tmp_path):
    out = tmp_path / 'out'
    demo = ros_process('demo', args=['--robots', '2', '--scenario', str(_short_team_scenario(tmp_path)),
                                     '--output', str(out), '--clock-offset', '1.0',
                                     '--tolerance', str(TOLERANCE_M), '--timeout', str(DEMO_TIMEOUT_S - 60)])
    code = demo.wait(DEMO_TIMEOUT_S)
    log = demo.log()
    assert code == 0, log
    # each robot's truth, estimates and located microphones came over its own namespace
    for robot in ('robot1', 'robot2'):
        assert f'__ns:=/{robot}' in log
        m = re.search(rf'{robot} alone: error ([0-9.inf]+) m; with the team: ([0-9.]+) m', log)
        assert m, log
        assert float(m.group(2)) <= TOLERANCE_M, log
    # robot 1's camera passes both wireless microphones (the default team scenario)
    assert re.search(r'robot1 alone: .*located: wireless_a, wireless_b', log), log
    team = float(re.search(r'team estimate \(robot1\): error ([0-9.]+) m', log).group(1))
    assert team <= TOLERANCE_M
    assert (out / 'team_evidence.png').stat().st_size > 10000
    assert {p.name for p in (out / 'logs').iterdir()} >= {
        f'robot{k}_{node}.log' for k in (1, 2) for node in ('simulator', 'mic_localizer', 'source_localizer')}
