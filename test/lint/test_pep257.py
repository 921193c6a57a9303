# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Docstring style: ament_pep257 where ROS provides it, pydocstyle with its conventions otherwise."""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
# ament_pep257's defaults: the pep257 convention minus these
IGNORE = 'D100,D101,D102,D103,D104,D105,D106,D107,D203,D212,D404'


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    try:
        from ament_pep257.main import main
    except ImportError:
        main = None
    if main is not None:
        rc = main(argv=[str(ROOT), 'test'])
        assert rc == 0, 'Found code style errors / warnings'
        return
    targets = [str(ROOT / d) for d in ('dynarray_ros', 'test', 'bench', 'launch') if (ROOT / d).is_dir()]
    targets.append(str(ROOT / 'setup.py'))
    proc = subprocess.run(
        [sys.executable, '-m', 'pydocstyle', '--convention=pep257', '--add-ignore=' + IGNORE, *targets],
        capture_output=True, text=True)
    assert proc.returncode == 0, 'pydocstyle found problems:\n' + proc.stdout + proc.stderr
