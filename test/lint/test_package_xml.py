# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
package.xml declares what the code needs, no more, each by a rosdep key verified in ros/rosdistro.

Read from the source with ``ast`` (every ``import`` and ``from ... import``, also inside functions):

- every third-party module imported under ``dynarray_ros/`` or ``launch/`` is provided by an
  ``exec_depend``; every package a launch file starts (``Node(package=...)``) too;
- every third-party module imported under ``test/`` is provided by an ``exec_depend`` or ``test_depend``;
- nothing declared is unused, and a key only the tests use is a ``test_depend``;
- every key whose recorded ``builds`` files exist (the C sources the build compiles) is a
  ``build_depend``, and a ``build_depend`` nothing builds is reported;
- every declared key is listed in ``rosdep_keys.yaml`` beside this file, which records where in
  ros/rosdistro it was found and what it installs on Ubuntu 24.04 (noble).

The standard library (``sys.stdlib_module_names``), the package itself and the repository's own test,
bench and docs modules are not dependencies.  No network: the rosdistro look-ups are recorded in the
YAML file.
"""

import ast
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path
import sys
import xml.etree.ElementTree as ElementTree

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = 'dynarray_ros'
KEYS_FILE = Path(__file__).with_name('rosdep_keys.yaml')
RUN_TIME_DIRS = ('dynarray_ros', 'launch')
TEST_DIRS = ('test',)
# the tests import helpers from these folders of the repository (put on sys.path by the tests)
LOCAL_MODULE_DIRS = ('test', 'bench', 'docs')
# package.xml format 3 dependency tags; `depend` is build + exec + test
EXEC_TAGS = ('exec_depend', 'depend')
TEST_TAGS = ('test_depend', 'depend')
BUILD_TAGS = ('build_depend', 'depend')
DEPENDENCY_TAGS = ('buildtool_depend', 'build_depend', 'build_export_depend', 'exec_depend', 'depend',
                   'test_depend', 'doc_depend')
# what a key may record as its reason to be declared
USE_FIELDS = ('imports', 'launched', 'runs', 'builds', 'needed_by')


@dataclass(frozen=True)
class CodeUse:
    """What the code needs: module or package name -> the first file (relative path) that needs it."""

    run_imports: dict
    test_imports: dict
    launched: dict
    files: frozenset = field(default_factory=frozenset)


def _python_files(dirs):
    for d in dirs:
        base = ROOT / d
        if base.is_dir():
            yield from sorted(p for p in base.rglob('*.py') if '__pycache__' not in p.parts)


def _local_modules():
    names = {PACKAGE}
    for p in _python_files(LOCAL_MODULE_DIRS):
        names.add(p.stem)
    return names


def imports_of_source(text):
    """Top-level names of every absolute import in ``text``, lazy (in-function) imports included."""
    names = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            names.extend(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.append(node.module.split('.')[0])
    return names


def launched_packages_of_source(text):
    """Package names given as a string ``package=`` keyword to any call (launch_ros ``Node``)."""
    names = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg == 'package' and isinstance(kw.value, ast.Constant) and isinstance(
                        kw.value.value, str):
                    names.append(kw.value.value)
    return names


def _third_party_imports(dirs, local):
    found = {}
    for path in _python_files(dirs):
        rel = path.relative_to(ROOT).as_posix()
        for name in imports_of_source(path.read_text(encoding='utf-8')):
            if name not in sys.stdlib_module_names and name not in local:
                found.setdefault(name, rel)
    return found


def code_use(verified):
    """Collect the imports and launched packages of this repository, and the files ``runs`` names."""
    local = _local_modules()
    launched = {}
    for path in _python_files(('launch',)):
        rel = path.relative_to(ROOT).as_posix()
        for name in launched_packages_of_source(path.read_text(encoding='utf-8')):
            if name != PACKAGE:
                launched.setdefault(name, rel)
    patterns = {entry[f] for entry in verified.values() for f in ('runs', 'builds') if f in entry}
    files = frozenset(p.relative_to(ROOT).as_posix() for pattern in patterns for p in ROOT.glob(pattern))
    return CodeUse(run_imports=_third_party_imports(RUN_TIME_DIRS, local),
                   test_imports=_third_party_imports(TEST_DIRS, local),
                   launched=launched, files=files)


def declared_dependencies(xml_text):
    """(tag, key) of every dependency element of a package.xml text, in document order."""
    root = ElementTree.fromstring(xml_text)
    return [(el.tag, (el.text or '').strip()) for el in root if el.tag in DEPENDENCY_TAGS]


def _close_over_needed_by(need, verified):
    """Add every key that a needed key cannot work without (``needed_by``), transitively."""
    changed = True
    while changed:
        changed = False
        for key, entry in verified.items():
            users = [k for k in entry.get('needed_by', ()) if k in need]
            if key not in need and users:
                need[key] = 'needed by ' + users[0]
                changed = True
    return need


def _needed_keys(imports, verified, problems):
    provider = {m: key for key, entry in verified.items() for m in entry.get('imports', ())}
    need = {}
    for module, where in imports.items():
        key = provider.get(module)
        if key is None:
            problems.append(f'{where} imports {module}, which no verified key provides '
                            f'(look it up in ros/rosdistro, then add it to {KEYS_FILE.name})')
        else:
            need.setdefault(key, f'{where} imports {module}')
    return need


def _run_time_keys(use, verified, problems):
    need = _needed_keys(use.run_imports, verified, problems)
    for package, where in use.launched.items():
        if verified.get(package, {}).get('launched'):
            need.setdefault(package, f'{where} starts {package}')
        else:
            problems.append(f'{where} starts package {package}, which is not a verified key '
                            f'with launched: true in {KEYS_FILE.name}')
    for key, entry in verified.items():
        hits = sorted(f for f in use.files if 'runs' in entry and fnmatch(f, entry['runs']))
        if hits:
            need.setdefault(key, f'{hits[0]} needs it to run')
    return _close_over_needed_by(need, verified)


def _check_known(declared, verified, not_keys, problems):
    seen = set()
    for tag, key in declared:
        if key in seen:
            problems.append(f'{key} is declared more than once')
        seen.add(key)
        if key in not_keys:
            problems.append(f'{key} ({tag}) is not usable: {not_keys[key]}')
        elif key not in verified:
            problems.append(f'{key} ({tag}) is not a verified rosdep key: check it in ros/rosdistro '
                            f'for jazzy/noble and record it in {KEYS_FILE.name}')


def find_problems(xml_text, use, verified, not_keys):
    """Every way the package.xml text disagrees with the code's needs or the verified keys."""
    problems = []
    declared = declared_dependencies(xml_text)
    _check_known(declared, verified, not_keys, problems)
    exec_keys = {key for tag, key in declared if tag in EXEC_TAGS}
    test_keys = {key for tag, key in declared if tag in TEST_TAGS}
    run_need = _run_time_keys(use, verified, problems)
    test_need = _close_over_needed_by(_needed_keys(use.test_imports, verified, problems), verified)
    for key, why in run_need.items():
        if key not in exec_keys:
            problems.append(f'{key} must be an exec_depend: {why}')
    for key, why in test_need.items():
        if key not in exec_keys | test_keys:
            problems.append(f'{key} must be a test_depend: {why}')
    for key in sorted(exec_keys - set(run_need)):
        if key in test_need:
            problems.append(f'{key} is an exec_depend but only tests use it: make it a test_depend')
        else:
            problems.append(f'{key} is declared but nothing uses it')
    for key in sorted(test_keys - exec_keys - set(run_need) - set(test_need)):
        problems.append(f'{key} is declared but nothing uses it')
    _check_build_keys(declared, use, verified, problems)
    return problems


def _check_build_keys(declared, use, verified, problems):
    build_keys = {key for tag, key in declared if tag in BUILD_TAGS}
    build_need = {}
    for key, entry in verified.items():
        hits = sorted(f for f in use.files if 'builds' in entry and fnmatch(f, entry['builds']))
        if hits:
            build_need[key] = f'the build compiles {hits[0]}'
    for key, why in build_need.items():
        if key not in build_keys:
            problems.append(f'{key} must be a build_depend: {why}')
    for key in sorted(build_keys - set(build_need)):
        problems.append(f'{key} is a build_depend but nothing is built with it')


def _load_keys():
    with open(KEYS_FILE, encoding='utf-8') as f:
        data = yaml.safe_load(f)
    return data['sources'], data['keys'], data.get('not_keys') or {}


SOURCES, VERIFIED, NOT_KEYS = _load_keys()
PACKAGE_XML = (ROOT / 'package.xml').read_text(encoding='utf-8')


@pytest.fixture(scope='module')
def repository_use():
    return code_use(VERIFIED)


@pytest.mark.linter
def test_package_xml_declares_what_the_code_uses(repository_use):
    problems = find_problems(PACKAGE_XML, repository_use, VERIFIED, NOT_KEYS)
    assert not problems, 'package.xml:\n' + '\n'.join(problems)


def _noble_resolves(noble):
    if isinstance(noble, dict):
        return set(noble) == {'pip'} and bool(noble['pip']) and all(isinstance(p, str) for p in noble['pip'])
    return isinstance(noble, list) and bool(noble) and all(isinstance(p, str) for p in noble)


@pytest.mark.linter
def test_every_verified_key_says_where_it_was_found_and_what_it_installs():
    problems = []
    declared = {key for _, key in declared_dependencies(PACKAGE_XML)}
    for key, entry in VERIFIED.items():
        if entry.get('file') not in SOURCES:
            problems.append(f'{key}: file {entry.get("file")!r} is not one of the recorded sources')
        if not _noble_resolves(entry.get('noble')):
            problems.append(f'{key}: noble must list apt packages or {{pip: [...]}}, '
                            f'not {entry.get("noble")!r}')
        if entry.get('file') == 'jazzy/distribution.yaml' and not (entry.get('repository')
                                                                   and entry.get('release')):
            problems.append(f'{key}: a ROS package needs its repository and release version')
        if not any(f in entry for f in USE_FIELDS):
            problems.append(f'{key}: no reason to be declared (one of {", ".join(USE_FIELDS)})')
        problems.extend(f'{key}: needed_by {k} is not a verified key'
                        for k in entry.get('needed_by', ()) if k not in VERIFIED)
        if key not in declared:
            problems.append(f'{key}: listed but package.xml does not declare it (stale entry)')
    problems.extend(f'{key} is both a verified key and a not_key' for key in set(VERIFIED) & set(NOT_KEYS))
    problems.extend(f'{source}: {commit!r} is not a commit id' for source, commit in SOURCES.items()
                    if not (isinstance(commit, str) and len(commit) == 40))
    assert not problems, f'{KEYS_FILE.name}:\n' + '\n'.join(problems)


def test_imports_are_read_from_the_whole_source():
    source = '\n'.join([
        'import os.path',
        'import numpy as np',
        'from scipy.signal import fftconvolve',
        'from . import sibling',
        'def open_stream():',
        '    import sounddevice as sd',
        '    if True:',
        '        from cv2 import aruco',
    ])
    assert imports_of_source(source) == ['os', 'numpy', 'scipy', 'sounddevice', 'cv2']
    assert launched_packages_of_source("Node(package='rviz2', executable='rviz2')\nf(package=name)") == [
        'rviz2']


PANDAS = {'file': 'rosdep/python.yaml', 'noble': ['python3-pandas'], 'imports': ['pandas']}
PLANTED = [
    # (case, replace this in package.xml, with this, extra verified keys, extra run-time imports, expected)
    ('import-undeclared', '<exec_depend>python3-yaml</exec_depend>', '', {}, {},
     'python3-yaml must be an exec_depend: '),
    ('not-a-key', '<exec_depend>python3-sounddevice-pip</exec_depend>',
     '<exec_depend>python3-sounddevice</exec_depend>', {}, {},
     'python3-sounddevice (exec_depend) is not usable'),
    ('unverified-key', '<exec_depend>python3-numpy</exec_depend>',
     '<exec_depend>python3-numpy</exec_depend><exec_depend>python3-pandas</exec_depend>', {}, {},
     'python3-pandas (exec_depend) is not a verified rosdep key'),
    ('portaudio-missing', '<exec_depend>portaudio19-dev</exec_depend>', '', {}, {},
     'portaudio19-dev must be an exec_depend: needed by python3-sounddevice-pip'),
    ('launched-undeclared', '<exec_depend>rviz2</exec_depend>', '', {}, {},
     'rviz2 must be an exec_depend: launch/dynarray.launch.py starts rviz2'),
    ('launch-runner-missing', '<exec_depend>ros2launch</exec_depend>', '', {}, {},
     'ros2launch must be an exec_depend: launch/dynarray.launch.py needs it'),
    ('run-time-as-test', '<exec_depend>python3-matplotlib</exec_depend>',
     '<test_depend>python3-matplotlib</test_depend>', {}, {}, 'python3-matplotlib must be an exec_depend'),
    ('test-only-as-exec', '<test_depend>python3-pytest</test_depend>',
     '<exec_depend>python3-pytest</exec_depend>', {}, {}, 'python3-pytest is an exec_depend but only tests'),
    ('unused', '<exec_depend>python3-numpy</exec_depend>',
     '<exec_depend>python3-numpy</exec_depend><exec_depend>python3-pandas</exec_depend>',
     {'python3-pandas': PANDAS}, {}, 'python3-pandas is declared but nothing uses it'),
    ('duplicate', '<test_depend>python3-pytest</test_depend>',
     '<test_depend>python3-pytest</test_depend><test_depend>python3-numpy</test_depend>', {}, {},
     'python3-numpy is declared more than once'),
    ('import-without-key', '', '', {}, {'pandas': 'dynarray_ros/core/table.py'},
     'dynarray_ros/core/table.py imports pandas, which no verified key provides'),
    ('build-headers-missing', '<build_depend>python3-dev</build_depend>', '', {}, {},
     'python3-dev must be a build_depend: the build compiles dynarray_ros/acoustics/'),
    ('build-key-unused', '<build_depend>python3-dev</build_depend>',
     '<build_depend>python3-dev</build_depend><build_depend>python3-numpy</build_depend>', {}, {},
     'python3-numpy is a build_depend but nothing is built with it'),
]


@pytest.mark.linter
@pytest.mark.parametrize('case, old, new, extra_keys, extra_imports, expected', PLANTED,
                         ids=[c[0] for c in PLANTED])
def test_a_planted_mistake_is_reported(repository_use, case, old, new, extra_keys, extra_imports, expected):
    if old:
        assert old in PACKAGE_XML, f'{case}: the planted edit does not apply to package.xml'
        xml_text = PACKAGE_XML.replace(old, new)
    else:
        xml_text = PACKAGE_XML
    use = CodeUse(run_imports={**repository_use.run_imports, **extra_imports},
                  test_imports=repository_use.test_imports, launched=repository_use.launched,
                  files=repository_use.files)
    problems = find_problems(xml_text, use, {**VERIFIED, **extra_keys}, NOT_KEYS)
    assert any(expected in p for p in problems), f'{case}: expected {expected!r} in {problems}'
