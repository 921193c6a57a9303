# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""docs/settings.md is what the settings dataclasses declare (regenerated and compared)."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / 'docs' / 'make_settings_doc.py'


def test_settings_doc_is_up_to_date():
    proc = subprocess.run([sys.executable, str(SCRIPT), '--check'], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr + proc.stdout


def test_every_tuning_section_has_a_settings_class():
    sys.path.insert(0, str(ROOT / 'docs'))
    try:
        import make_settings_doc
    finally:
        sys.path.remove(str(ROOT / 'docs'))
    from dynarray_ros.core.array_config import TUNING_SECTIONS
    declared = [cls.SECTION for classes in make_settings_doc.NODES.values() for cls in classes]
    assert sorted(declared) == sorted(TUNING_SECTIONS)
    assert len(set(declared)) == len(declared)
