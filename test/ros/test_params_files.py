# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
config/live.yaml and config/replay.yaml: started with ``--params-file``, the installed nodes hold the values.

Each file is given to the installed executables (separate processes over DDS); the nodes' parameter
services then report every value of the file (a key the node does not declare would be ignored by ROS
without a word: here it fails). live.yaml writes out the nodes' defaults, which must be the bounded ones
of a live robot; replay.yaml must make the localizers process every input on the bag's clock.
"""

import pytest
import yaml

pytest.importorskip('rclpy')

from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.parameter import parameter_value_to_python  # noqa: E402

from conftest import call_service, INSTALL_CONFIG, ROOT  # noqa: E402
from dynarray_ros.audio.capture_settings import CaptureSettings  # noqa: E402
from dynarray_ros.core.tunables import tunables_of  # noqa: E402
from dynarray_ros.ros import audio_capture, mic_discovery  # noqa: E402
from dynarray_ros.ros.node_parameters import MIC_LOCALIZER, SOURCE_LOCALIZER  # noqa: E402

#: the section of a parameters file that applies to every node
ALL_NODES = '/**'
#: a PortAudio device no machine has: audio_capture keeps running and retrying (its live behaviour)
MISSING_DEVICE = 'no_such_dynarray_input_device'
#: the nodes started with each file
FILES = {'live.yaml': ('audio_capture', 'mic_localizer', 'source_localizer', 'mic_discovery'),
         'replay.yaml': ('mic_localizer', 'source_localizer')}


def _file(name):
    return yaml.safe_load((ROOT / 'config' / name).read_text())


def _expected(contents, node):
    """Parameters ``{name: value}`` the file gives ``node`` (its own section over the shared one)."""
    values = dict(contents.get(ALL_NODES, {}).get('ros__parameters', {}))
    values.update(contents.get(f'/**/{node}', {}).get('ros__parameters', {}))
    return values


def _defaults():
    """``{node: {parameter: default}}`` from the nodes' tables and settings dataclasses."""
    capture = {name: default for name, default, _ in audio_capture.TEXT_PARAMETERS}
    for cls in (CaptureSettings, audio_capture.PublisherSettings):
        capture.update((name, default) for name, default, _ in tunables_of(cls))
    return {'audio_capture': capture,
            'mic_localizer': {s.name: s.default for s in MIC_LOCALIZER},
            'source_localizer': {s.name: s.default for s in SOURCE_LOCALIZER},
            'mic_discovery': {s.name: s.default for s in mic_discovery.PARAMETERS}}


def test_live_file_writes_out_the_defaults_of_every_node():
    contents = _file('live.yaml')
    defaults = _defaults()
    assert {k for k in contents if k != ALL_NODES} == {f'/**/{n}' for n in FILES['live.yaml']}
    for node in FILES['live.yaml']:
        own = contents[f'/**/{node}']['ros__parameters']
        assert set(own) <= set(defaults[node]), f'{node}: {set(own) - set(defaults[node])} not declared'
        assert {k: defaults[node][k] for k in own} == own, node
    assert _expected(contents, 'mic_localizer')['use_sim_time'] is False


def test_default_lag_and_queues_are_bounded_for_a_live_robot():
    defaults = _defaults()
    assert defaults['mic_localizer']['max_image_lag'] > 0.0  # 0 would let the image backlog grow
    for node in ('mic_localizer', 'source_localizer', 'audio_capture'):
        assert 0 < defaults[node]['queue_size'] <= 1000, node


def test_replay_file_processes_every_input_on_the_bag_clock():
    contents = _file('replay.yaml')
    defaults = _defaults()
    ml, sl = _expected(contents, 'mic_localizer'), _expected(contents, 'source_localizer')
    assert ml['use_sim_time'] is True and sl['use_sim_time'] is True
    assert ml['max_image_lag'] == 0.0
    assert ml['queue_size'] > defaults['mic_localizer']['queue_size']
    assert sl['queue_size'] > defaults['source_localizer']['queue_size']


def _get(node, spin_until, target, names):
    client = node.create_client(GetParameters, f'/{target}/get_parameters')
    response = call_service(client, GetParameters.Request(names=list(names)), spin_until)
    node.destroy_client(client)
    return response.values


@pytest.mark.ros
@pytest.mark.parametrize('file_name', sorted(FILES))
def test_installed_nodes_take_the_file(file_name, ros_process, ros_node):
    path = INSTALL_CONFIG / file_name
    assert path.is_file(), f'{path} is not installed'
    contents = yaml.safe_load(path.read_text())
    args = ('--ros-args', '--params-file', str(path))
    procs = {n: ros_process(n, args=args, params={'device': MISSING_DEVICE} if n == 'audio_capture' else None)
             for n in FILES[file_name]}
    node, spin_until = ros_node('params_file_checker')
    for name in FILES[file_name]:
        expected = _expected(contents, name)
        values = _get(node, spin_until, name, expected)
        assert all(v.type != ParameterType.PARAMETER_NOT_SET for v in values), (name, expected, values)
        assert dict(zip(expected, map(parameter_value_to_python, values))) == expected, name
    spin_until(lambda: False, 1.0)
    assert all(p.running() for p in procs.values()), {n: p.log() for n, p in procs.items()}
