# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Message codecs: one module per message kind, the only place that message is built or read.

Byte-level work is delegated to the ROS-free core (``audio.audio_packet``, ``vision.image_encoding``) so
it can be fuzzed without ROS; a codec only moves values between messages and arrays. Every reader raises
one of the project's error classes (``AudioPacketError``, ``ImageEncodingError``,
:class:`~dynarray_ros.ros.codecs.stamps.ConversionError`) with a message that names the problem, so a node
callback can catch it, warn, count it and carry on.
"""
