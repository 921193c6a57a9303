# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
launch/dynarray.launch.py: every launch argument declared is used, every remap and parameter is wired.

``launch`` and ``launch_ros`` need not be installed: the file is parsed with ``ast`` and every name it
imports from them is replaced by a recorder (a class that keeps its call's arguments), so
``generate_launch_description()`` runs and its result is a tree of recorded calls to inspect: which
``LaunchConfiguration`` each node's namespace, condition, remappings and parameters refer to. Where
``launch_ros`` is installed the real description is built too and must declare the same arguments.
"""

import ast
import importlib.util
from pathlib import Path
import sys
import types

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / 'launch' / 'dynarray.launch.py'
#: the topics a robot's graph may name differently, each remapped by launch argument ``<topic>_topic``
TOPICS = ('audio', 'image_raw', 'camera_info', 'odom', 'cmd_vel')
#: launch argument that starts each node of the package (the simulator keeps ``simulate``)
NODE_SWITCHES = {'audio_capture': 'capture', 'mic_localizer': 'mic_localizer',
                 'source_localizer': 'source_localizer', 'mic_discovery': 'discovery'}
#: arguments a user of the launch file relies on (README's Launch section)
REQUIRED_ARGUMENTS = ({'namespace', 'params_file', 'array_file', 'device', 'use_sim_time', 'simulate',
                       'scenario_file', 'rate_factor', 'rviz'}
                      | set(NODE_SWITCHES.values()) | {f'{t}_topic' for t in TOPICS})


class Recorded:
    """A call of a launch class: its name, positional and keyword arguments."""

    def __init__(self, *args, **kwargs):
        self.args = args
        self.kwargs = kwargs

    def __repr__(self):
        return f'{type(self).__name__}{self.args}{self.kwargs}'


def _launch_imports(tree):
    """``{module: [names]}`` of every ``from launch... / launch_ros... import`` of the parsed file."""
    found = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module.split('.')[0] in ('launch', 'launch_ros'):
            found.setdefault(node.module, []).extend(a.name for a in node.names)
        elif isinstance(node, ast.Import):
            assert not any(a.name.split('.')[0] in ('launch', 'launch_ros') for a in node.names), \
                'the launch file imports launch modules with `from ... import` only'
    return found


def _load(module_name):
    spec = importlib.util.spec_from_file_location(module_name, LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _recorded_description(monkeypatch):
    """The launch file's description built with recorders in place of launch and launch_ros."""
    tree = ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))
    imports = _launch_imports(tree)
    assert imports, 'the launch file imports nothing from launch / launch_ros'
    modules = {}
    for module_name, names in imports.items():
        parts = module_name.split('.')
        for prefix in ('.'.join(parts[:k]) for k in range(1, len(parts) + 1)):
            if prefix not in modules:
                modules[prefix] = types.ModuleType(prefix)
                monkeypatch.setitem(sys.modules, prefix, modules[prefix])
        for name in names:
            setattr(modules[module_name], name, type(name, (Recorded,), {}))
    return _load('dynarray_launch_recorded').generate_launch_description()


@pytest.fixture
def recorded(monkeypatch):
    """The recorded description (see `_recorded_description`)."""
    return _recorded_description(monkeypatch)


def _walk(value):
    """Every recorded call inside ``value`` (nested in arguments, lists, tuples and dicts)."""
    if isinstance(value, Recorded):
        yield value
        for v in list(value.args) + list(value.kwargs.values()):
            yield from _walk(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _walk(v)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _walk(v)


def _calls(description, name):
    return [c for c in _walk(description) if type(c).__name__ == name]


def _config(value):
    """Name of the launch argument ``value`` is (a ``LaunchConfiguration``), else None."""
    return value.args[0] if type(value).__name__ == 'LaunchConfiguration' else None


def _configs_in(value):
    return {c.args[0] for c in _walk(value) if type(c).__name__ == 'LaunchConfiguration'}


def _nodes(description):
    return {n.kwargs['executable']: n for n in _calls(description, 'Node')}


def test_every_declared_argument_is_used_and_every_used_one_declared(recorded):
    declared = [c.args[0] for c in _calls(recorded, 'DeclareLaunchArgument')]
    assert len(declared) == len(set(declared)), f'declared twice: {declared}'
    used = _configs_in(recorded)
    assert set(declared) - used == set(), 'declared but never used'
    assert used - set(declared) == set(), 'used but never declared'
    assert REQUIRED_ARGUMENTS <= set(declared), REQUIRED_ARGUMENTS - set(declared)
    for c in _calls(recorded, 'DeclareLaunchArgument'):
        assert 'default_value' in c.kwargs and c.kwargs.get('description'), f'{c.args[0]}: default and text'


def test_each_package_node_has_its_switch_namespace_params_file_and_remaps(recorded):
    nodes = _nodes(recorded)
    defaults = {c.args[0]: c.kwargs['default_value'] for c in _calls(recorded, 'DeclareLaunchArgument')}
    assert set(NODE_SWITCHES) | {'simulator', 'rviz2'} == set(nodes)
    for exe, switch in NODE_SWITCHES.items():
        node = nodes[exe]
        assert node.kwargs['package'] == 'dynarray_ros' and node.kwargs['name'] == exe
        assert _config(node.kwargs['namespace']) == 'namespace'
        assert _config(node.kwargs['condition'].args[0]) == switch
        params = node.kwargs['parameters']
        # the file first, so that the explicit arguments after it win
        assert _config(params[0]) == 'params_file', params
        explicit = {k: v for d in params[1:] for k, v in d.items()}
        assert _config(explicit['array_file']) == 'array_file'
        assert _config(explicit['use_sim_time']) == 'use_sim_time'
        assert ('device' in explicit) == (exe == 'audio_capture')
        remaps = dict(node.kwargs['remappings'])
        assert {t: _config(v) for t, v in remaps.items()} == {t: f'{t}_topic' for t in TOPICS}
    # the nodes a live robot needs by default; the ones that need hardware or drive the robot on request
    assert {exe for exe, s in NODE_SWITCHES.items() if defaults[s] == 'true'} == {'mic_localizer',
                                                                                  'source_localizer'}
    assert _configs_in(nodes['audio_capture'].kwargs['parameters'][2]['device']) == {'device'}
    # remaps equal to the topic names by default: an unchanged launch uses the nodes' own topics
    assert all(defaults[f'{t}_topic'] == t for t in TOPICS)


def test_simulator_and_rviz_keep_their_options(recorded):
    nodes = _nodes(recorded)
    sim = nodes['simulator']
    assert _config(sim.kwargs['condition'].args[0]) == 'simulate'
    assert {k: _config(v) for k, v in sim.kwargs['parameters'][0].items()} == {
        'array_file': 'array_file', 'scenario_file': 'scenario_file', 'rate_factor': 'rate_factor',
        'publish_clock': 'use_sim_time'}
    assert {t: _config(v) for t, v in dict(sim.kwargs['remappings']).items()} == {
        t: f'{t}_topic' for t in TOPICS}
    rviz = nodes['rviz2']
    assert _config(rviz.kwargs['condition'].args[0]) == 'rviz'
    assert _configs_in(rviz.kwargs['parameters']) == {'use_sim_time'}


def test_the_default_files_are_shipped_config_files(recorded):
    defaults = {c.args[0]: c.kwargs['default_value'] for c in _calls(recorded, 'DeclareLaunchArgument')}
    for arg, name in (('params_file', 'live.yaml'), ('array_file', 'array.yaml'),
                      ('scenario_file', 'scenario_default.yaml')):
        parts = defaults[arg].args[0]
        assert parts[1:] == ['config', name], parts
        assert type(parts[0]).__name__ == 'FindPackageShare' and parts[0].args == ('dynarray_ros',)
        assert (ROOT / 'config' / name).is_file()
    assert (ROOT / 'config' / 'replay.yaml').is_file()


def test_every_started_executable_is_an_entry_point():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    table = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and any(getattr(t, 'id', None) == 'EXECUTABLES' for t in n.targets))
    executables = set(ast.literal_eval(table))
    assert set(NODE_SWITCHES) | {'simulator'} <= executables, executables


def test_real_launch_builds_the_same_arguments():
    with pytest.MonkeyPatch.context() as mp:
        declared = {c.args[0] for c in _calls(_recorded_description(mp), 'DeclareLaunchArgument')}
    if importlib.util.find_spec('launch_ros') is None:
        pytest.skip('launch_ros is not installed: the recorded description is all that can be checked')
    from launch import LaunchDescription
    description = _load('dynarray_launch_real').generate_launch_description()
    assert isinstance(description, LaunchDescription)
    assert {a.name for a in description.get_launch_arguments()} == declared
