# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The demo's node arguments: the localizers get config/replay.yaml on the simulator's wall-clock stamps."""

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
