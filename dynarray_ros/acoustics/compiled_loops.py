# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The package's compiled loops, imported in one place: one clear message where they were not built.

``gather_loops``, ``level_loops`` and ``evidence_loops`` are C extensions beside their sources
(``*_loops.c``, see ``docs/architecture.md``, "Compiled loops"), built by ``setup.py``: ``colcon build`` for
an install, ``bash scripts/setup.sh`` (or ``python setup.py build_ext --inplace``) for the source tree.
"""

try:
    from dynarray_ros.acoustics import evidence_loops, gather_loops, level_loops
except ImportError as err:        # a source tree whose C loops were not built
    raise ImportError('the compiled loops of dynarray_ros.acoustics (gather_loops.c, level_loops.c, '
                      'evidence_loops.c) are not built: run `bash scripts/setup.sh`, or `python setup.py '
                      'build_ext --inplace` for the source tree, or `colcon build` for an install') from err

__all__ = ['evidence_loops', 'gather_loops', 'level_loops']
