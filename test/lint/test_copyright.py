# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Every source file carries the project's copyright and licence lines (ament_copyright's check)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCE_DIRS = ('dynarray_ros', 'test', 'bench', 'launch', 'scripts')


def _sources():
    for d in SOURCE_DIRS:
        base = ROOT / d
        if base.is_dir():
            yield from sorted(p for p in base.rglob('*.py') if '__pycache__' not in p.parts)
    yield ROOT / 'setup.py'


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    missing = []
    for path in _sources():
        head = path.read_text(encoding='utf-8').splitlines()[:5]
        text = '\n'.join(head)
        if 'Copyright' not in text or 'Apache License' not in text:
            missing.append(str(path.relative_to(ROOT)))
    assert not missing, 'files without the copyright/licence header:\n' + '\n'.join(missing)
