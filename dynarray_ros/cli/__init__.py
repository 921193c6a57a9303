# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
ROS-free command-line executables.

``evaluate``, ``calibrate_camera``, ``check_array``, ``make_markers`` and ``calibrate_latency``.  They
import the layers below; nothing imports them.
"""
