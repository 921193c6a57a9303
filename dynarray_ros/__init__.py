# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""dynarray_ros: dynamic microphone arrays for ROS 2.

The modules directly in this package form a ROS-free core (numpy/scipy/OpenCV only, no ``rclpy``);
``dynarray_ros.nodes`` holds the thin rclpy nodes that convert messages and call the core.
"""

__version__ = '0.1.0'
