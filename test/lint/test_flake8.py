# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Code style: ament_flake8 where ROS provides it, plain flake8 otherwise (same configuration)."""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    try:
        from ament_flake8.main import main_with_errors
    except ImportError:
        main_with_errors = None
    if main_with_errors is not None:
        rc, errors = main_with_errors(argv=[str(ROOT)])
        assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + '\n'.join(errors)
        return
    proc = subprocess.run(
        [sys.executable, '-m', 'flake8', '--config', str(ROOT / '.flake8'), str(ROOT)],
        capture_output=True, text=True)
    assert proc.returncode == 0, 'flake8 found problems:\n' + proc.stdout + proc.stderr
