# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Thin rclpy nodes: each converts messages, holds state and calls the ROS-free core."""
