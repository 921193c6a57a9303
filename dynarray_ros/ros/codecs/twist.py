# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The ``cmd_vel`` velocity command: geometry_msgs/TwistStamped (Jazzy's diff_drive_controller) or Twist.

A command is a body-frame forward speed (m/s, ``linear.x``) and turn rate (rad/s, ``angular.z``); the
other components are zero. ``stamped`` chooses the message: TwistStamped carries the time of the command
and the robot's base frame in its header.
"""

from typing import Tuple

from geometry_msgs.msg import Twist, TwistStamped

from dynarray_ros.ros.codecs.stamps import header


def cmd_vel_type(stamped: bool):
    """Return the message class of ``cmd_vel``: TwistStamped when ``stamped``, else Twist."""
    return TwistStamped if stamped else Twist


def velocity_command(linear: float, angular: float, stamped: bool, stamp=0, base_frame: str = ''):
    """
    Build a ``cmd_vel`` message: forward speed ``linear`` (m/s) and turn rate ``angular`` (rad/s).

    With ``stamped``, a TwistStamped with header (``stamp``: Time, int ns or float s; ``base_frame``);
    else a plain Twist (``stamp`` and ``base_frame`` unused).
    """
    twist = Twist()
    twist.linear.x = float(linear)
    twist.angular.z = float(angular)
    if not stamped:
        return twist
    return TwistStamped(header=header(stamp, base_frame), twist=twist)


def velocity_of(msg) -> Tuple[float, float]:
    """Read ``(linear.x m/s, angular.z rad/s)`` of a Twist or a TwistStamped."""
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    return float(twist.linear.x), float(twist.angular.z)
