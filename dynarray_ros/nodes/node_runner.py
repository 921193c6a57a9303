# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``main`` shared by the long-running nodes: start-up refusals exit 2, Ctrl-C and shutdown exit 0."""

import sys
from typing import Callable, Optional, Tuple, Type

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from dynarray_ros.array_config import ArrayConfigError


def run_node(name: str, factory: Callable[[], Node], args=None,
             refusals: Tuple[Type[BaseException], ...] = (),
             on_exit: Optional[Callable[[Node], None]] = None) -> int:
    """
    Initialise rclpy, build the node with ``factory`` and spin it until shutdown.

    A bad array file, a bad parameter or any exception in ``refusals`` raised while the node is built is a
    start-up refusal: the reason goes to stderr (no traceback) and the return value is 2. ``on_exit`` runs
    while rclpy is still up, before the node is destroyed (e.g. to stop the robot). Returns the process
    exit status: 0 after a normal shutdown.
    """
    rclpy.init(args=args)
    try:
        node = factory()
    except (ArrayConfigError, ParameterException, ValueError) + tuple(refusals) as exc:
        print(f'{name}: refused at start-up: {type(exc).__name__}: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if on_exit is not None and rclpy.ok():
            on_exit(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
