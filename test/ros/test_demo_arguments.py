# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The demo's node arguments: the localizers get config/replay.yaml on the simulator's wall-clock stamps.

A team's nodes each get their robot's namespace, index and id.
"""

from argparse import Namespace
from pathlib import Path

import yaml

from dynarray_ros.ros.demo import NODES, node_arguments


def test_localizers_process_every_input_and_keep_the_wall_clock():
    args = node_arguments(Namespace(rate_factor=3.0), '/a/array.yaml', '/a/scene.yaml')
    assert set(args) == set(NODES)
    for name in ('mic_localizer', 'source_localizer'):
        ros_args = args[name]
        path = Path(ros_args[ros_args.index('--params-file') + 1])
        assert path.name == 'replay.yaml' and path.is_file()
        assert yaml.safe_load(path.read_text())['/**/mic_localizer']['ros__parameters']['max_image_lag'] == 0
        # a -p after the file wins over it: the demo has no /clock
        assert ros_args.index('use_sim_time:=false') > ros_args.index('--params-file')
        assert 'array_file:=/a/array.yaml' in ros_args
    assert '--params-file' not in args['simulator'] and 'rate_factor:=3.0' in args['simulator']


def test_team_nodes_run_in_their_namespaces_with_their_robot_index_and_id():
    from dynarray_ros.ros.team_demo import team_node_arguments
    args = team_node_arguments(Namespace(rate_factor=1.0, robots=3, clock_offset=1.0), '/a/array.yaml',
                               '/a/team.yaml')
    assert set(args) == {(f'robot{k}', n) for k in (1, 2, 3) for n in NODES}
    for k in (1, 2, 3):
        for node in NODES:
            ros_args = args[(f'robot{k}', node)]
            assert ros_args[:2] == ['-r', f'__ns:=/robot{k}'] and 'array_file:=/a/array.yaml' in ros_args
        sim = args[(f'robot{k}', 'simulator')]
        assert f'robot_index:={k - 1}' in sim and 'scenario_file:=/a/team.yaml' in sim
        assert f'clock_offset:={1.0 if k == 2 else 0.0}' in sim
        assert f'robot_id:=robot{k}' in args[(f'robot{k}', 'source_localizer')]
        assert '--params-file' in args[(f'robot{k}', 'mic_localizer')]
