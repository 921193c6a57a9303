# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
The team-evidence topics (std_msgs/UInt8MultiArray): build and read.

The message's ``data`` is exactly the bytes of ``acoustics.team_packet`` (versioned, self-describing); its
``layout`` stays empty. A plain byte array needs no custom message type, so every robot's build of the
package (an ament_python package has no .msg) can read it.
"""

import array

from std_msgs.msg import UInt8MultiArray

from dynarray_ros.acoustics.team_packet import decode, encode, TeamMessage


def team_message(message: TeamMessage) -> UInt8MultiArray:
    """Return the UInt8MultiArray carrying ``message`` (``team_packet.encode``)."""
    out = UInt8MultiArray()
    out.data = array.array('B', encode(message))
    return out


def read_team_message(msg: UInt8MultiArray) -> TeamMessage:
    """Decode a received UInt8MultiArray; ``team_packet.TeamPacketError`` (a ValueError) when unreadable."""
    return decode(bytes(msg.data))
