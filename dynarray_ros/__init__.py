# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
dynarray_ros: dynamic microphone arrays for ROS 2.

Sub-packages by role; imports run one way only (``docs/architecture.md``, checked by
``test/lint/test_import_direction.py``)::

    ros, cli  ->  evaluation  ->  simulation  ->  calibration  ->  vision  ->  core
                                             ->  acoustics    ->  audio   ->  core

Only :mod:`dynarray_ros.ros` imports rclpy or message packages.
"""

__version__ = '0.1.0'
