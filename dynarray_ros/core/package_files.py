# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Where the package's shipped files (``config/*``) are: the installed share directory, else the source tree.

A colcon install puts them under ``<prefix>/share/dynarray_ros``; the ament index finds that prefix when
it is sourced, and the share directory next to the installed Python package is found without it.  A
source checkout (tests run without an install, ``demo --core-only``) uses the repository's ``config/``.
"""

from pathlib import Path

PACKAGE = 'dynarray_ros'


def _share_directories():
    try:
        from ament_index_python.packages import get_package_share_directory
        yield Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, ValueError, OSError):
        # ament index absent, or this package not in it (PackageNotFoundError is a KeyError)
        pass
    here = Path(__file__).resolve()
    for prefix in here.parents:
        yield prefix / 'share' / PACKAGE


def config_file(name: str) -> Path:
    """
    Path of the shipped ``config/<name>``: installed copy first, else the source tree's.

    The source tree's path is returned when no copy exists, so a missing file fails where it is opened,
    with its path in the message.
    """
    for share in _share_directories():
        candidate = share / 'config' / name
        if candidate.is_file():
            return candidate
    return Path(__file__).resolve().parents[2] / 'config' / name
