# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
requirements.txt asks for what the design uses and pins nothing the code does not need.

- OpenCV is ``opencv-python-headless``: the package uses only OpenCV's main modules (``cv2.aruco`` is
  one since 4.7), no contrib module and no GUI, and runs on 4.x and 5.x alike;
- no upper bound (``<``, ``<=``, ``~=``, ``!=``) on any package: a robot's newer numpy or OpenCV is not
  refused by a guess;
- exact pins (``==``) only for the ROS 2 Jazzy wheels from PyPI, which are built as one set and must
  match each other.
"""

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[2]
# name, then an optional version clause: PEP 508 without extras or markers, which the file does not use
REQUIREMENT = re.compile(r'^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)\s*(?P<spec>.*)$')
# the PyPI ROS 2 build: exact versions that belong together
PINNED_PREFIX = 'ros-jazzy-'


def requirements(path=ROOT / 'requirements.txt'):
    """Return ``[(name, spec)]`` of the requirement lines, comments and blank lines left out."""
    out = []
    for line in path.read_text().splitlines():
        text = line.split('#', 1)[0].strip()
        if not text:
            continue
        m = REQUIREMENT.match(text)
        assert m, f'requirements.txt: cannot read {line!r}'
        out.append((m.group('name').lower(), m.group('spec').replace(' ', '')))
    return out


@pytest.mark.linter
def test_opencv_is_the_headless_main_build():
    names = {name for name, _ in requirements()}
    assert 'opencv-python-headless' in names
    assert not names & {'opencv-contrib-python-headless', 'opencv-contrib-python', 'opencv-python'}


@pytest.mark.linter
def test_no_upper_bounds():
    bounded = [(n, s) for n, s in requirements() if re.search(r'<|~=|!=', s)]
    assert not bounded, f'upper bounds the code does not need: {bounded}'


@pytest.mark.linter
def test_exact_pins_only_for_the_ros_wheels():
    pinned = [n for n, s in requirements() if '==' in s and not n.startswith(PINNED_PREFIX)]
    assert not pinned, f'exact pins outside the ROS 2 wheels: {pinned}'


@pytest.mark.linter
def test_the_checks_can_fail(tmp_path):
    bad = tmp_path / 'requirements.txt'
    bad.write_text('numpy>=1.24,<2  # a guess\nopencv-contrib-python-headless==4.14.0.94\n')
    got = requirements(bad)
    assert ('numpy', '>=1.24,<2') in got
    assert any(re.search(r'<', s) for _, s in got)
    assert any('==' in s and not n.startswith(PINNED_PREFIX) for n, s in got)
