# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Imports run one way only: each sub-package of ``dynarray_ros`` may import only the layers below it.

The import graph is read from the source with ``ast`` (every ``import`` and ``from ... import``, also
inside functions), so a lazy import cannot hide a dependency.  What is checked:

- the layer table :data:`MAY_IMPORT` (vision and acoustics never import each other; runtime code never
  imports simulation or evaluation; ``ros`` and ``cli`` never import each other);
- only ``dynarray_ros.ros`` imports rclpy or ROS message / interface packages;
- no module imports another module's private name (``from x import _helper``).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'dynarray_ros'

# layer -> the layers it may import (itself always allowed)
MAY_IMPORT = {
    'core': set(),
    'audio': {'core'},
    'acoustics': {'audio', 'core'},
    'vision': {'core'},
    'calibration': {'vision', 'core'},
    'simulation': {'acoustics', 'vision', 'calibration', 'audio', 'core'},
    'evaluation': {'simulation', 'acoustics', 'vision', 'calibration', 'audio', 'core'},
    'ros': {'evaluation', 'simulation', 'acoustics', 'vision', 'calibration', 'audio', 'core'},
    'cli': {'evaluation', 'simulation', 'acoustics', 'vision', 'calibration', 'audio', 'core'},
}
ROS_ONLY_LAYER = 'ros'
# top-level modules that are part of ROS (client library, interfaces, launch, tf); not allowed below ros/
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosgraph_msgs', 'std_srvs', 'launch',
               'launch_ros', 'tf2_ros', 'message_filters', 'cv_bridge', 'sensor_msgs_py'}


def _is_ros_module(top):
    return top in ROS_MODULES or top.endswith('_msgs') or top.endswith('_srvs')


def _module_name(path):
    rel = path.relative_to(ROOT).with_suffix('')
    parts = list(rel.parts)
    if parts[-1] == '__init__':
        parts = parts[:-1]
    return '.'.join(parts)


def _imports(path):
    """(imported module, imported names, line) of every import in ``path``, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    module = _module_name(path)
    package = module if path.name == '__init__.py' else module.rpartition('.')[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            names = tuple(a.name for a in node.names)
            if node.module is None:  # from . import a, b -> the modules a, b
                for name in names:
                    yield f'{target}.{name}', (), node.lineno
            else:
                yield target, names, node.lineno


def _layer(module):
    parts = module.split('.')
    return parts[1] if len(parts) > 1 and parts[0] == 'dynarray_ros' else None


def _violations():
    problems = []
    for path in sorted(PACKAGE.rglob('*.py')):
        module = _module_name(path)
        layer = _layer(module)
        for target, names, line in _imports(path):
            where = f'{path.relative_to(ROOT)}:{line}'
            top = target.split('.')[0]
            if layer != ROS_ONLY_LAYER and _is_ros_module(top):
                problems.append(f'{where}: {module} imports {target} (only dynarray_ros.ros may use ROS)')
            if top != 'dynarray_ros':
                continue
            to = _layer(target)
            if layer is None or to is None:
                problems.append(f'{where}: {module} imports {target} (outside the sub-packages)')
            elif to != layer and to not in MAY_IMPORT[layer]:
                problems.append(f'{where}: {layer} may not import {to} ({module} imports {target})')
            private = [n for n in names if n.startswith('_') and not n.startswith('__')]
            if private and target != module:
                problems.append(f'{where}: {module} imports private {private} from {target}')
    return problems


def test_every_module_is_in_a_layer():
    stray = [p.relative_to(ROOT) for p in PACKAGE.glob('*.py') if p.name != '__init__.py']
    assert not stray, f'modules outside the sub-packages: {stray}'
    layers = {p.name for p in PACKAGE.iterdir() if (p / '__init__.py').is_file()}
    assert layers == set(MAY_IMPORT), f'sub-packages {sorted(layers)} vs layer table {sorted(MAY_IMPORT)}'


def test_imports_follow_the_layers():
    problems = _violations()
    assert not problems, 'imports against the direction:\n' + '\n'.join(problems)


@pytest.mark.parametrize('source, expected', [
    ('from dynarray_ros.acoustics.gcc_phat import gcc_phat\n', 'vision may not import acoustics'),
    ('def f():\n    from dynarray_ros.evaluation import scenes\n', 'vision may not import evaluation'),
    ('import rclpy\n', 'only dynarray_ros.ros may use ROS'),
    ('from sensor_msgs.msg import Image\n', 'only dynarray_ros.ros may use ROS'),
    ('from dynarray_ros.core.geometry import _check_rotation\n', 'imports private'),
    ('from ..acoustics import evidence_grid\n', 'vision may not import acoustics'),
])
def test_the_check_finds_a_planted_violation(tmp_path, monkeypatch, source, expected):
    # the check must fail on each kind of violation (a test that cannot fail proves nothing)
    package = tmp_path / 'dynarray_ros'
    for layer in MAY_IMPORT:
        (package / layer).mkdir(parents=True)
        (package / layer / '__init__.py').write_text('')
    (package / '__init__.py').write_text('')
    (package / 'vision' / 'planted.py').write_text(source)
    monkeypatch.setattr(__import__(__name__), 'ROOT', tmp_path)
    monkeypatch.setattr(__import__(__name__), 'PACKAGE', package)
    problems = _violations()
    assert any(expected in p for p in problems), problems
