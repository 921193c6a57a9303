# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""Parameter descriptors and ``main`` of every node (start-up refusal: exit status 2; shutdown: 0)."""

import sys
from typing import Callable, Optional, Tuple, Type

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from dynarray_ros.core.array_config import ArrayConfigError


def describe(text: str, lo=None, hi=None, integer: bool = False,
             read_only: bool = False) -> ParameterDescriptor:
    """Descriptor with ``text``, an optional [lo, hi] range (integer or floating point), read-only flag."""
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
    return d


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
