# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Time stamps: ``builtin_interfaces/Time`` <-> integer nanoseconds or float seconds, and message headers.

Integer nanoseconds are exact; float seconds are only used where a caller wants them (a float64 holds
today's epoch seconds to about 0.2 us). Every ``stamp`` argument of the builders in this package may be a
``builtin_interfaces/Time``, an ``rclpy.time.Time``, a Python/numpy **integer of nanoseconds** or a
**float of seconds**.
"""

import math

from builtin_interfaces.msg import Time
import numpy as np
from std_msgs.msg import Header

NS_PER_S = 1_000_000_000


class ConversionError(ValueError):
    """A message whose content cannot be converted (e.g. NaN pose, negative time); names the problem."""


def time_to_ns(stamp) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (or anything with ``sec``/``nanosec``)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds ``ns`` >= 0 (exact)."""
    ns = int(ns)
    if ns < 0:
        raise ConversionError(f'time {ns} ns is negative; builtin_interfaces/Time cannot hold it')
    sec, nanosec = divmod(ns, NS_PER_S)
    if sec >= 2 ** 31:
        raise ConversionError(f'time {sec} s does not fit in builtin_interfaces/Time (int32 seconds)')
    return Time(sec=sec, nanosec=nanosec)


def time_to_seconds(stamp) -> float:
    """Float seconds of a Time message (the integer seconds and nanoseconds are added in that order)."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def seconds_to_time(seconds: float) -> Time:
    """
    ``builtin_interfaces/Time`` of ``seconds`` >= 0, rounded to the nearest nanosecond.

    The whole and fractional seconds are split before scaling, so no precision beyond the float's own is
    lost: ``time_to_seconds(seconds_to_time(s)) == s`` to within the float's resolution.
    """
    if not math.isfinite(seconds):
        raise ConversionError(f'time {seconds} s is not finite')
    whole = math.floor(seconds)
    return ns_to_time(int(whole) * NS_PER_S + round((seconds - whole) * NS_PER_S))


def to_time(stamp) -> Time:
    """``builtin_interfaces/Time`` of a Time, an ``rclpy.time.Time``, integer ns or float s."""
    if isinstance(stamp, Time):
        return stamp
    if hasattr(stamp, 'to_msg'):
        return stamp.to_msg()  # rclpy.time.Time
    if isinstance(stamp, (int, np.integer)):
        return ns_to_time(stamp)  # integer nanoseconds
    return seconds_to_time(float(stamp))


def header(stamp, frame_id: str) -> Header:
    """``std_msgs/Header`` of ``stamp`` (any form :func:`to_time` takes) in ``frame_id``."""
    return Header(stamp=to_time(stamp), frame_id=frame_id)
