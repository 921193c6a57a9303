# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""The ``audio`` packet (sensor_msgs/PointCloud2, one FLOAT32 field per microphone): build and read."""

from typing import List, Optional, Sequence

from sensor_msgs.msg import PointCloud2, PointField

from dynarray_ros.audio.audio_packet import decode_packet, DecodedPacket, MAX_SAMPLES, pack_packet
from dynarray_ros.ros.codecs.stamps import header


def audio_to_pointcloud2(frames, channel_names: Sequence[str], stamp, frame_id: str) -> PointCloud2:
    """
    Build one ``audio`` packet.

    Parameters
    ----------
    frames : array_like, shape (n_ch, n_samples)
        Samples (full scale +-1.0), sent as little-endian float32.
    channel_names : sequence of str, length n_ch
        Microphone names (the field names).
    stamp : builtin_interfaces/Time, int or float
        Acquisition time of the first sample: a Time message, integer nanoseconds or float seconds.
    frame_id : str
        The base frame.

    """
    fields, data, step = pack_packet(frames, channel_names)
    n = len(data) // step
    msg = PointCloud2(header=header(stamp, frame_id), height=1, width=n, is_bigendian=False,
                      point_step=step, row_step=step * n, is_dense=True)
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in fields]
    msg.data = data
    return msg


def pointcloud2_to_audio(msg: PointCloud2, expected_names: Optional[Sequence[str]] = None,
                         max_samples: int = MAX_SAMPLES) -> DecodedPacket:
    """
    Read an ``audio`` packet: :func:`~dynarray_ros.audio.audio_packet.decode_packet` on the message's values.

    Raises
    ------
    AudioPacketError
        With the reason (wrong names, types, sizes, truncated data, ...).

    """
    return decode_packet(msg.fields, msg.data, msg.width, msg.height, msg.point_step, msg.row_step,
                         msg.is_bigendian, expected_names=expected_names, max_samples=max_samples)


def names_of(msg: PointCloud2) -> List[str]:
    """Field names of a PointCloud2, in order."""
    return [f.name for f in msg.fields]
