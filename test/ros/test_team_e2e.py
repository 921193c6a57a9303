# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Three installed fusion nodes (/robot1..3, separate processes) localize one source as a team over DDS.

The packets and poses of team scene 0 (``evaluation.team_trials``: 3 robots with their own 2 microphones
in their own thirds of a reverberant room) are published to each node's ``audio`` and ``odom``; robot 2's
clock runs 1 s ahead (its audio and odometry stamps), robot 3 is killed after half of its tour. The core
alone gives 0.075 / 1.564 / 0.016 m per robot and 0.014 m for the team on this scene.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from dynarray_ros.evaluation import team_trials  # noqa: E402
from dynarray_ros.ros.team_playback import RobotPlayback  # noqa: E402

pytestmark = [pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[2]
ROBOTS = ('robot1', 'robot2', 'robot3')
CLOCK_OFFSET_S = {'robot1': 0.0, 'robot2': 1.0, 'robot3': 0.0}
KILLED, KILLED_AFTER = 'robot3', 2          # killed after its first 2 of 4 locations


def _array_file(tmp_path):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text(encoding='utf-8'))
    doc['frames']['world'] = 'map'
    path = tmp_path / 'array.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_three_nodes_localize_together_with_a_clock_offset_and_a_killed_robot(ros_process, ros_node,
                                                                              tmp_path):
    per_robot, recordings = team_trials.record_team(0)
    truth = per_robot[0].source_position
    path = _array_file(tmp_path)
    procs = {r: ros_process('source_localizer', {'array_file': str(path), 'robot_id': r, 'queue_size': 1000,
                                                 'team_snapshot_period': 1.0, 'extraction.period': 0.0},
                            args=['--ros-args', '-r', f'__ns:=/{r}']) for r in ROBOTS}
    node, spin_until = ros_node('team_driver')
    robots = {r: RobotPlayback(node, r, per_robot[i], recordings[i], CLOCK_OFFSET_S[r])
              for i, r in enumerate(ROBOTS)}
    assert spin_until(lambda: all(rb.connected() for rb in robots.values()), 60.0)
    for k in range(per_robot[0].n_locations):
        for r, rb in robots.items():
            if r == KILLED and k >= KILLED_AFTER:
                continue
            rb.play(k)
            spin_until(lambda: False, 0.2)
        if k == KILLED_AFTER - 1:
            # let robot 3 process what it has and share it, then kill it mid-run; every packet gives a
            # source but the first of its stream (no pose before it yet), as for the survivors below
            done = spin_until(lambda: robots[KILLED].n_source >= 10 * KILLED_AFTER - 1, 120.0)
            assert done, procs[KILLED].log()
            spin_until(lambda: False, 2.0)
            procs[KILLED].proc.kill()
    survivors = [r for r in ROBOTS if r != KILLED]
    # every packet gives a source but the first of a stream (no pose before it yet): 39 of 40
    n_packets = 10 * per_robot[0].n_locations - 1
    assert spin_until(lambda: all(robots[r].n_source >= n_packets for r in survivors), 240.0), \
        {r: robots[r].n_source for r in survivors}
    spin_until(lambda: False, 3.0)        # the last increments arrive
    errors = {r: robots[r].errors(truth)[0] for r in survivors}
    alone = {r: robots[r].errors(truth)[1] for r in survivors}
    print('team errors', errors, 'alone', alone)
    assert max(errors.values()) <= 0.25, (errors, alone)
    # robot 2 alone is lost (1.56 m in the core); with the team it is not, its clock 1 s ahead or not
    assert alone['robot2'] > 0.5 > errors['robot2']
    assert np.linalg.norm(robots['robot1'].source - robots['robot2'].source) <= 0.1
